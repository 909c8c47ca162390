#!/usr/bin/env python3
"""Watches a run from anywhere over zenoh: prints the replay server's, the learner's and the
evaluations' metrics as the hub bridge publishes them (JSON under gcrl/<run>/metrics/*).
Proves that a non-Rust client can follow a run; needs only the zenoh Python package of the
bridge's zenoh version:

    pip install eclipse-zenoh==1.10.2
    python3 deploy/watch_metrics.py --connect tcp/10.0.0.1:7447 --run point-u-sac [--count N]
"""

import argparse
import json
import sys

import zenoh

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--connect", required=True, help="the hub bridge's endpoint, e.g. tcp/10.0.0.1:7447")
p.add_argument("--run", required=True, help="run name")
p.add_argument("--count", type=int, default=0, help="stop after this many messages (0: never)")
args = p.parse_args()

config = zenoh.Config()
config.insert_json5("mode", '"client"')
config.insert_json5("connect/endpoints", json.dumps([args.connect]))
config.insert_json5("scouting/multicast/enabled", "false")

FIELDS = {
    "replay": [
        "inserted_transitions",
        "inserted_episodes",
        "sampled_batches",
        "recent_success",
        "rejected_messages",
        "newest_policy_version",
    ],
    "learner": [
        "updates",
        "weight_version",
        "updates_per_s",
        "scalars.critic_loss",
        "scalars.actor_loss",
    ],
    "eval": ["env_steps", "weight_version", "hard_success", "train_goal_success"],
}


def field(metrics, key):
    """A top-level field, or `scalars.NAME` from the learner's named scalars."""
    if key.startswith("scalars."):
        return dict(metrics.get("scalars", [])).get(key.split(".", 1)[1])
    return metrics.get(key)


with zenoh.open(config) as session:
    subscriber = session.declare_subscriber(f"gcrl/{args.run}/metrics/*")
    seen = 0
    for sample in subscriber:
        kind = str(sample.key_expr).rsplit("/", 1)[-1]
        try:
            metrics = json.loads(sample.payload.to_string())
        except (ValueError, UnicodeDecodeError) as e:
            print(f"{kind}: not JSON ({e})", file=sys.stderr)
            continue
        values = {k: field(metrics, k) for k in FIELDS.get(kind, sorted(metrics))}
        shown = " ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in values.items()
        )
        print(f"{kind:8s} {shown}", flush=True)
        seen += 1
        if args.count and seen >= args.count:
            break
