#!/usr/bin/env python3
"""The RIS paper's Figure 4 (right): mean xy distance between pi_H's predicted subgoal and
the oracle midpoint on a fixed set of (s, g) pairs, over training, from learner.csv files
(column subgoal_error, logged by the learner's probe), one line per file.
usage: bench/plot_subgoal_error.py OUT.png TITLE NAME=learner.csv [NAME=learner.csv ...]
Also writes OUT.csv (name, updates, subgoal_error) next to the figure."""

import csv
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

out, title, series = sys.argv[1], sys.argv[2], sys.argv[3:]
fig, ax = plt.subplots(figsize=(6.5, 4))
rows_out = []
for item in series:
    label, path = item.split("=", 1)
    pts = [(int(r["updates"]), float(r["subgoal_error"])) for r in csv.DictReader(open(path))]
    pts = [(u, e) for u, e in pts if math.isfinite(e)]
    if not pts:
        sys.exit(f"{path}: no finite subgoal_error values")
    ax.plot([p[0] for p in pts], [p[1] for p in pts], label=label, lw=1)
    rows_out += [(label, u, e) for u, e in pts]
ax.set_xlabel("learner updates (= environment steps after the first 2000)")
ax.set_ylabel("distance to oracle subgoal (xy)")
ax.set_title(title)
ax.grid(alpha=0.3)
ax.legend()
fig.tight_layout()
fig.savefig(out, dpi=120)
with open(out.rsplit(".", 1)[0] + ".csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["name", "updates", "subgoal_error"])
    w.writerows(rows_out)
print(f"wrote {out}")
