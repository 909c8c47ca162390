#!/usr/bin/env python3
"""RIS learner update: this project's Rust update vs the PyTorch anchor
(bench/torch_ris_update.py), same shapes (state 31, action 8, [256, 256]),
batch 256 and 2048, 1 and 2 threads on both sides, interleaved rounds in one command.

usage: bench/ris_vs_torch.py RUST_BENCH_BINARY ANCHOR_SCRIPT OUT_PREFIX [ROUNDS]
(bench/ris_vs_torch.sh builds the binary and calls this.) CONFIGS="256x1,2048x2" measures
only those batch x thread pairs (default: batch 256 and 2048 at 1 and 2 threads). Writes
OUT_PREFIX.csv (medians), OUT_PREFIX_rounds.csv (every round), OUT_PREFIX.md and
OUT_PREFIX.png (each round's speed-up against the host's sgemm rate then); prints the table.
BACKENDS="gemm,mkl" times the Rust update once per library of its products in every round
(`gemm`: the gemm crate, the default; `mkl`: Intel MKL from GCRL_MKL_LIB), each against the
same round's PyTorch time.
"""

import csv
import datetime
import os
import re
import statistics
import subprocess
import sys
import time

from pool_rounds import median_interval

rust_bin, anchor, out_prefix = sys.argv[1:4]
rounds = sys.argv[4] if len(sys.argv) > 4 else "5"
if not rounds.isdigit() or int(rounds) < 1:
    sys.exit(f"ris_vs_torch: ROUNDS={rounds!r}: expected a positive whole number")
rounds = int(rounds)


def parse_configs(text):
    try:
        pairs = [tuple(int(v) for v in c.split("x")) for c in text.split(",")]
    except ValueError:
        pairs = []
    if not pairs or any(len(p) != 2 or min(p) < 1 for p in pairs):
        sys.exit(f"ris_vs_torch: CONFIGS={text!r}: expected BATCHxTHREADS[,...], e.g. 256x1,2048x2")
    return pairs


configs = parse_configs(os.environ.get("CONFIGS", "256x1,2048x1,256x2,2048x2"))
backends = os.environ.get("BACKENDS", "gemm").split(",")
if (
    not backends
    or any(bk not in ("gemm", "mkl") for bk in backends)
    or len(set(backends)) < len(backends)
):
    sys.exit(f"ris_vs_torch: BACKENDS={os.environ['BACKENDS']!r}: expected gemm, mkl or gemm,mkl")
if "mkl" in backends and not os.environ.get("GCRL_MKL_LIB"):
    sys.exit("ris_vs_torch: BACKENDS has mkl but GCRL_MKL_LIB is not set (deploy/install-mkl.sh)")
BACKEND_NAME = {"gemm": "gemm crate", "mkl": "mkl"}


def rust(b, t, backend):
    env = dict(os.environ)
    if backend != "mkl":
        env.pop("GCRL_MKL_LIB", None)
    out = subprocess.run(
        [rust_bin, str(b), "--threads", str(t), "--only", "state 31"],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    ).stdout
    used = re.search(r"matrix products: (.*)", out)
    used = used.group(1).strip() if used else "an unknown library (no 'matrix products:' line)"
    if used != BACKEND_NAME[backend]:
        sys.exit(f"ris_vs_torch: asked for {backend}, the benchmark ran on {used}")
    isa = re.search(r"kernels: (.*)", out)
    rust_isa.add(isa.group(1).strip() if isa else "unknown")
    m = re.search(
        r"median\s+([\d.]+) ms.*?([\d.]+) GFLOP/s, ([\d.]+) of the reference product's rate"
        r" \(([\d.]+) GFLOP/s",
        out,
    )
    if not m:
        sys.exit(f"ris_vs_torch: no RIS timing line in the benchmark's output:\n{out}")
    return tuple(float(g) for g in m.groups())


rust_isa = set()
TORCH_ISA = subprocess.run(
    [sys.executable, "-c", "import torch; print(torch.backends.cpu.get_cpu_capability())"],
    check=True,
    capture_output=True,
    text=True,
).stdout.strip()


def torch(b, t):
    iters = "10" if b >= 1024 else "30"
    out = subprocess.run(
        [sys.executable, anchor, str(b), "31", "8", iters, str(t)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return float(re.search(r"\(([\d.]+) ms/update\)", out).group(1))


# Measured here: right after a two-thread AVX-512 run the next run is up to 30% slower for a
# few seconds (the cores' clock recovering), so every measurement starts after a pause, and
# the order of the two sides alternates between rounds.
PAUSE_S = 5


def paused(f, *args):
    time.sleep(PAUSE_S)
    return f(*args)


SGEMM = """
import sys, time, torch
torch.set_num_threads(int(sys.argv[1]))
a, b = torch.randn(256, 256), torch.randn(256, 2048)
for _ in range(20): a @ b
best = 1e9
for _ in range(5):
    t = time.perf_counter()
    for _ in range(50): a @ b
    best = min(best, (time.perf_counter() - t) / 50)
print(2 * 256 * 256 * 2048 / best / 1e9)
"""


def sgemm(b, t):
    # The machine's sgemm rate now (MKL through PyTorch, 256x256 by 256x2048, best of 5).
    out = subprocess.run(
        [sys.executable, "-c", SGEMM, str(t)], check=True, capture_output=True, text=True
    ).stdout
    return float(out.strip())


# One entry per (batch, threads, backend); PyTorch's time of the round is repeated in each.
samples = {
    (c, bk): {
        "rust": [],
        "torch": [],
        "ratio": [],
        "gflops": [],
        "sgemm": [],
        "paired": [],
        "paired_fraction": [],
        "order": [],
    }
    for c in configs
    for bk in backends
}
sides = [("rust", bk) for bk in backends] + [("torch", None)]
for r in range(rounds):
    # The order of the sides rotates from round to round.
    order = sides[r % len(sides) :] + sides[: r % len(sides)]
    for c in configs:
        got = {
            side: paused(rust, *c, side[1]) if side[0] == "rust" else paused(torch, *c)
            for side in order
        }
        sg = paused(sgemm, *c)
        tm = got[("torch", None)]
        for bk in backends:
            s = samples[(c, bk)]
            ms, gf, paired_fraction, paired = got[("rust", bk)]
            s["paired"].append(paired)
            s["paired_fraction"].append(paired_fraction)
            s["sgemm"].append(sg)
            s["rust"].append(ms)
            s["gflops"].append(gf)
            s["torch"].append(tm)
            s["ratio"].append(tm / ms)
            s["order"].append(" ".join(x[1] or x[0] for x in order))
        print(
            f"round {r + 1}/{rounds} batch {c[0]} threads {c[1]}: "
            + ", ".join(f"rust/{bk} {got[('rust', bk)][0]:.1f} ms" for bk in backends)
            + f", torch {tm:.1f} ms",
            file=sys.stderr,
        )

with open(out_prefix + "_rounds.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(
        [
            "round",
            "batch",
            "threads",
            "backend",
            "order",
            "rust_ms",
            "torch_ms",
            "speedup",
            "sgemm_gflops",
            "paired_gflops",
            "paired_fraction",
        ]
    )
    for ((b, t), bk), s in samples.items():
        for r, (o, rm, tm, q, sg, pg, pf) in enumerate(
            zip(
                s["order"],
                s["rust"],
                s["torch"],
                s["ratio"],
                s["sgemm"],
                s["paired"],
                s["paired_fraction"],
            )
        ):
            w.writerow([r + 1, b, t, bk, o, rm, tm, round(q, 3), round(sg, 1), pg, pf])

rows = []
for ((b, t), bk), s in samples.items():
    rust_ms, torch_ms = statistics.median(s["rust"]), statistics.median(s["torch"])
    ratios = s["ratio"]
    ci_lo, ci_hi = median_interval(ratios)
    rows.append(
        dict(
            batch=b,
            threads=t,
            backend=bk,
            rust_ms=round(rust_ms, 2),
            torch_ms=round(torch_ms, 2),
            speedup=round(statistics.median(ratios), 2),
            speedup_min=round(min(ratios), 2),
            speedup_max=round(max(ratios), 2),
            speedup_ci90_low=round(ci_lo, 2),
            speedup_ci90_high=round(ci_hi, 2),
            rust_gflops=round(statistics.median(s["gflops"]), 1),
            sgemm_gflops=round(statistics.median(s["sgemm"]), 1),
            sgemm_fraction=round(
                statistics.median(g / m for g, m in zip(s["gflops"], s["sgemm"])), 2
            ),
            paired_gflops=round(statistics.median(s["paired"]), 1),
            paired_fraction=round(statistics.median(s["paired_fraction"]), 2),
            paired_fraction_min=min(s["paired_fraction"]),
            paired_fraction_max=max(s["paired_fraction"]),
        )
    )
with open(out_prefix + ".csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)

# Imported only now: the measured rounds above run PyTorch in subprocesses of their own.
import torch as _t  # noqa: E402

cpu = subprocess.run(["bench/cpu_label.sh"], capture_output=True, text=True).stdout.strip()
commit = subprocess.run(["bench/commit_label.sh"], capture_output=True, text=True).stdout.strip()
command = " ".join(
    [
        f"{v}={os.environ[v]}"
        for v in ("CONFIGS", "BACKENDS", "ISA", "OUT_PREFIX")
        if v in os.environ
    ]
    + ["bench/ris_vs_torch.sh", str(rounds)]
)
lines = [
    "# RIS learner update: Rust vs PyTorch",
    "",
    f"Measured {datetime.date.today()} on {cpu} ({subprocess.run(['nproc'], capture_output=True, text=True).stdout.strip()} cores), "
    f"commit {commit}, torch {_t.__version__}; command: `{command}` ({rounds} interleaved rounds, "
    f"medians; the speed-up is the median over rounds of torch time / Rust time measured back to back, "
    f"each run after a {PAUSE_S} s pause, the order of the sides rotating between rounds).",
    f"Instruction sets: the Rust update's kernels {', '.join(sorted(rust_isa))}; PyTorch's {TORCH_ISA}"
    + (" (both capped at AVX2 on this CPU: ISA=avx2)." if os.environ.get("ISA") == "avx2" else "."),
    "GEMM: the library the Rust update's products ran on (`gemm`: the gemm crate; `mkl`: Intel MKL,",
    "the library PyTorch's products run on, loaded from GCRL_MKL_LIB).",
    "Shapes: state 31, action 8 (the ant), networks [256, 256], I = 10 subgoals, one full RIS iteration",
    "(critic, high-level policy, actor, Polyak) on a synthetic batch.",
    "",
    "The update's rate counts only its matrix products (`Ris::update_flops`); the sgemm rate is",
    "PyTorch/MKL's 256x256 by 256x2048 product at the same thread count, measured in each round",
    "after both sides. The paired rate is the same product on the Rust update's own library, in its",
    "process, one product before each update of a round (its columns split over the threads as the",
    "networks split their batches): the update's fraction of it is the update's overhead over its",
    "kernel, measured in the same seconds of the host (median over rounds of each round's fraction).",
    "",
    "| batch | threads | GEMM | Rust ms | PyTorch ms | speed-up (min-max) | 90% interval of the median | Rust GFLOP/s | sgemm GFLOP/s | fraction of sgemm | paired GFLOP/s | fraction of paired (min-max) |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|",
]
for r in rows:
    lines.append(
        f"| {r['batch']} | {r['threads']} | {r['backend']} | {r['rust_ms']} | {r['torch_ms']} | "
        f"{r['speedup']}x ({r['speedup_min']}-{r['speedup_max']}) | "
        f"{r['speedup_ci90_low']}-{r['speedup_ci90_high']} | {r['rust_gflops']} | "
        f"{r['sgemm_gflops']} | {r['sgemm_fraction']} | {r['paired_gflops']} | "
        f"{r['paired_fraction']} ({r['paired_fraction_min']}-{r['paired_fraction_max']}) |"
    )
lines += [
    "",
    "(90% interval: percentile bootstrap over the rounds. Every round: "
    f"`{os.path.basename(out_prefix)}_rounds.csv`; plot: `{os.path.basename(out_prefix)}.png`.)",
]
open(out_prefix + ".md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
for ((b, t), bk), s in samples.items():
    label = f"batch {b}, {t} thread{'s' if t > 1 else ''}, {bk}"
    ax.scatter(s["sgemm"], s["ratio"], label=label)
    ax2.scatter(s["paired"], s["paired_fraction"], label=label)
ax.axhline(2.0, color="grey", lw=0.8, ls="--")
ax.axhline(1.5, color="grey", lw=0.8, ls=":")
ax.set_xlabel("sgemm GFLOP/s in the round (MKL, the host's speed then)")
ax.set_ylabel("speed-up: PyTorch ms / Rust ms")
ax.set_title("Rust vs PyTorch, per round")
ax.legend(fontsize=8)
ax2.axhline(0.9, color="grey", lw=0.8, ls="--")
ax2.set_xlabel("paired product GFLOP/s in the round (the update's library, its process)")
ax2.set_ylabel("update GFLOP/s / paired product GFLOP/s")
ax2.set_title("the update's fraction of its kernel, per round")
fig.suptitle(f"RIS update ({rounds} rounds, commit {commit})")
fig.tight_layout()
fig.savefig(out_prefix + ".png", dpi=120)
