"""The TensorBoard event files a short cluster run writes under runs/<run>/tb/, read back
with tbparse and with TensorBoard's own event reader, hold the values of the run's CSVs
(eval.csv, learner.csv, progress.csv, replay.csv) at the same steps, under the field's
tag names."""

import csv
import math
import os
import subprocess
from pathlib import Path

import pytest
from tbparse import SummaryReader
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

ROOT = Path(__file__).resolve().parents[2]
CLUSTER = ROOT / os.environ.get("CARGO_TARGET_DIR", "target") / "release" / "cluster"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    if not CLUSTER.exists():
        pytest.fail(f"{CLUSTER} is missing: build the binaries first (cargo build --release)")
    out = tmp_path_factory.mktemp("runs")
    # The learner logs every 0.5 s: an idle machine runs the 8000 steps in a few seconds,
    # shorter than the config's 5 s.
    config = out / "box2d-odac.toml"
    text = (ROOT / "deploy/configs/box2d-odac.toml").read_text()
    assert "log_every_s = 5.0" in text
    config.write_text(text.replace("log_every_s = 5.0", "log_every_s = 0.5"))
    subprocess.run(
        [
            str(CLUSTER),
            "--config",
            str(config),
            "--run",
            f"tb-test-{os.getpid()}",
            "--run-dir",
            str(out),
            "--env-steps",
            "8000",
        ],
        check=True,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        timeout=300,
    )
    return out / f"tb-test-{os.getpid()}"


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def assert_mirrored(scalars, table, step_column, tag, column):
    """Every finite value of `column` is logged under `tag` at its row's step. A step can
    hold several values (a learner window without an update repeats the update count), so
    the values are compared as sorted lists per step; NaNs are not mirrored."""
    group = scalars[scalars["tag"] == tag]
    logged = {}
    for step, value in zip(group["step"], group["value"]):
        logged.setdefault(int(step), []).append(float(value))
    written = {}
    for r in table:
        if math.isfinite(float(r[column])):
            written.setdefault(int(r[step_column]), []).append(float(r[column]))
    assert logged.keys() == written.keys(), tag
    for step, values in written.items():
        got, want = sorted(logged[step]), sorted(values)
        assert len(got) == len(want) and all(map(close, got, want)), (tag, step, got, want)


def close(a, b):
    # Scalars are stored as f32.
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)


def test_tbparse_reads_the_csv_values_under_the_fields_tags(run_dir):
    scalars = SummaryReader(str(run_dir / "tb")).scalars
    by_tag = {tag: dict(zip(g["step"], g["value"])) for tag, g in scalars.groupby("tag")}
    evals = rows(run_dir / "eval.csv")
    assert evals, "the run evaluated at least once"
    assert_mirrored(scalars, evals, "env_steps", "eval/success_rate", "hard_success")
    assert_mirrored(scalars, evals, "env_steps", "eval/final_distance", "hard_final_distance")
    learner = rows(run_dir / "learner.csv")
    assert learner
    assert_mirrored(scalars, learner, "updates", "losses/critic_loss", "critic_loss")
    assert_mirrored(scalars, learner, "updates", "losses/model_nll", "model_nll")
    assert_mirrored(scalars, learner, "updates", "charts/updates_per_s", "updates_per_s")
    progress = rows(run_dir / "progress.csv")
    last = progress[-1]
    step = int(last["env_steps"])
    assert close(by_tag["charts/episodes"][step], float(last["episodes"]))
    # SPS = env steps / wall-clock seconds since the start, read a moment after the CSV's.
    assert math.isclose(by_tag["charts/SPS"][step], step / float(last["elapsed_s"]), rel_tol=0.05)
    replay = rows(run_dir / "replay.csv")
    r = replay[-1]
    assert close(
        by_tag["replay/stored_transitions"][int(r["inserted_transitions"])],
        float(r["stored_transitions"]),
    )


def test_tensorboards_own_reader_sees_every_roles_file(run_dir):
    files = sorted(p.name for p in (run_dir / "tb").iterdir())
    roles = {name.rsplit(".", 1)[1] for name in files}
    assert roles == {"eval", "learner", "launcher", "replay"}, files
    for name in files:
        acc = EventAccumulator(str(run_dir / "tb" / name))
        acc.Reload()
        tags = acc.Tags()["scalars"]
        assert tags, f"{name} holds scalars"
        for tag in tags:
            events = acc.Scalars(tag)
            assert events and all(math.isfinite(e.value) for e in events), tag
