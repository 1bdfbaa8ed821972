"""Guidance figures from a virtual MagPen's ground truth.

Reads the ``--truth`` CSV of ``haptics virtual-board magpen`` and prints, over the rows where a
participant was drawing, the median distance of the pen to the path and of the magnet to the
pen (mm), as JSON::

    python python/tools/magpen_truth_stats.py truth.csv
"""

from __future__ import annotations

import csv
import json
import math
import statistics
import sys


def truth_stats(path: str) -> dict[str, float | int]:
    """Medians over the drawing rows of ``path`` (mm), the rows and the strokes drawn."""
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["drawing"] == "1"]
    if not rows:
        raise ValueError(f"{path}: no row with drawing = 1 (no participant drew)")
    off_path = [float(r["pen_path_m"]) for r in rows]
    magnet_pen = [
        math.hypot(
            float(r["magnet_x_m"]) - float(r["pen_x_m"]),
            float(r["magnet_y_m"]) - float(r["pen_y_m"]),
        )
        for r in rows
    ]
    return {
        "rows": len(rows),
        # `strokes` counts the strokes finished before the row: the last drawn is that + 1.
        "strokes_drawn": max(int(r["strokes"]) for r in rows) + 1,
        "pen_path_mm_median": statistics.median(off_path) * 1e3,
        "magnet_pen_mm_median": statistics.median(magnet_pen) * 1e3,
    }


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: magpen_truth_stats.py TRUTH.csv", file=sys.stderr)
        return 2
    try:
        print(json.dumps(truth_stats(argv[0])))
    except (OSError, ValueError, KeyError) as e:
        print(f"magpen_truth_stats: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
