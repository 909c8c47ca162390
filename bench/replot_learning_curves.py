#!/usr/bin/env python3
"""Redraws the figure of learning-curve pages (written by plot_learning_curve.py) from their
committed merged CSV, without the runs:
    bench/replot_learning_curves.py docs/results/ris_point_u.md [PAGE.md ...]
Each page's title is its first line, its figure and CSV sit beside it under the name its
image link gives, and the evaluation interval is the one of the config named in its command
(`[eval] interval_env_steps`, else the default 5000 of config/src/actor.rs). The page's text
is left as it is: it describes the runs, and only the drawing is redone (e.g. after the
bucketing rule changed: one evaluation per seed and bucket, `curves.bucketed`)."""

import csv
import os
import re
import sys
import tomllib

from plot_learning_curve import plot  # bench/plot_learning_curve.py

DEFAULT_INTERVAL = 5000


def page_parts(md_path):
    """(title, png path, csv path, eval interval) of a page, or a reason it is skipped."""
    with open(md_path) as f:
        text = f.read()
    title = text.splitlines()[0].removeprefix("# ").strip()
    image = re.search(r"!\[learning curve\]\(([\w.-]+)\.png\)", text)
    if not image:
        return "no learning-curve figure"
    folder = os.path.dirname(md_path)
    png, csv_path = (os.path.join(folder, f"{image[1]}.{ext}") for ext in ("png", "csv"))
    if not os.path.exists(csv_path):
        return f"no {csv_path}"
    config = re.search(r"deploy/configs/[\w.-]+\.toml", text)
    if not config or not os.path.exists(config[0]):
        return "its command names no config of this checkout"
    with open(config[0], "rb") as f:
        interval = tomllib.load(f).get("eval", {}).get("interval_env_steps", DEFAULT_INTERVAL)
    return title, png, csv_path, interval


def main():
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    for md_path in sys.argv[1:]:
        parts = page_parts(md_path)
        if isinstance(parts, str):
            print(f"{md_path}: skipped ({parts})")
            continue
        title, png, csv_path, interval = parts
        with open(csv_path) as f:
            rows = [{**r, "seed": int(r["seed"])} for r in csv.DictReader(f)]
        if not rows:
            print(f"{md_path}: skipped (no rows in {csv_path})")
            continue
        plot(rows, interval, title, png)
        print(f"{md_path}: redrew {png} (interval {interval})")


if __name__ == "__main__":
    main()
