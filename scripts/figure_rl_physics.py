"""Draw docs/figures/rl_physics_gaps.png: RL's gap to the best other planner by field size.

Reads the rows ``scripts/bench_rl_physics.py --out`` wrote (one JSON object per field and
planner), takes on each field the best mission (and flight) time of the planners that are not
RL, and plots, per field size, each RL variant's mean gap to it with its worst as a whisker.
The table beside the figure (``--csv``) holds the same numbers.

    python scripts/figure_rl_physics.py docs/data/rl_physics_20.jsonl docs/data/rl_physics_50.jsonl
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # this checkout's code, not another editable install

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agri_gym.files import atomic_output  # noqa: E402

#: How the RL labels of the bench's rows read in the figure.
NAMES = {
    "rl:None": "rl (policy + turn-aware descent)",
    "rl-policy": "rl-policy (the physics policy alone)",
    "rl:planners/rl/weights/agrispray_maskppo.zip": "rl with the canvas policy + descent",
    "rl-policy:planners/rl/weights/agrispray_maskppo.zip": "the canvas policy alone (before)",
}


def gaps(rows: list[dict[str, object]], key: str) -> dict[tuple[int, str], list[float]]:
    """(field side, RL label) -> the gap (%) to the best other planner on each field."""
    by_field: dict[str, dict[str, float]] = defaultdict(dict)
    side: dict[str, int] = {}
    for row in rows:
        name = str(row["field"])
        by_field[name][str(row["planner"])] = float(row[key])  # type: ignore[arg-type]
        side[name] = int(name.split("-")[1].split("x")[0])
    out: dict[tuple[int, str], list[float]] = defaultdict(list)
    for name, values in by_field.items():
        others = [v for k, v in values.items() if not k.startswith("rl")]
        if not others:
            continue
        best = min(others)
        for label, value in values.items():
            if label.startswith("rl"):
                out[side[name], label].append(100.0 * (value / best - 1.0))
    return out


def main() -> None:
    """Read the rows, write the figure and the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rows", nargs="+", type=Path, help="JSONL files of bench_rl_physics.py")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "docs" / "figures" / "rl_physics_gaps.png"
    )
    parser.add_argument("--csv", type=Path, default=ROOT / "docs" / "data" / "rl_physics_gaps.csv")
    args = parser.parse_args()
    rows = [json.loads(line) for p in args.rows for line in p.read_text().splitlines() if line]
    table = []
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, key, title in zip(
        axes, ("mission_time_s", "flight_time_s"), ("mission time", "flight time"), strict=True
    ):
        found = gaps(rows, key)
        sides = sorted({s for s, _ in found})
        labels = sorted({lab for _, lab in found}, key=lambda lab: list(NAMES).index(lab)
                        if lab in NAMES else len(NAMES))  # fmt: skip
        width = 0.8 / max(len(labels), 1)
        for i, label in enumerate(labels):
            x, mean, worst = [], [], []
            for k, side in enumerate(sides):
                values = found.get((side, label))
                if not values:
                    continue
                x.append(k + (i - (len(labels) - 1) / 2) * width)
                mean.append(float(np.mean(values)))
                worst.append(float(np.max(values)))
                table.append(
                    [key, side, label, len(values), round(mean[-1], 2), round(worst[-1], 2)]
                )
            err = [np.zeros(len(mean)), np.array(worst) - np.array(mean)]
            ax.bar(x, mean, width, yerr=err, capsize=3, label=NAMES.get(label, label))
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xticks(range(len(sides)), [f"{s}x{s}" for s in sides])
        ax.set_title(f"gap to the best other planner, {title}")
        ax.set_ylabel("mean gap (%), whisker: worst field")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    with atomic_output(args.out) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    with atomic_output(args.csv) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["objective", "side", "planner", "fields", "mean_gap_pct", "worst_pct"])
        writer.writerows(table)
    print(f"wrote {args.out} and {args.csv}")


if __name__ == "__main__":
    main()
