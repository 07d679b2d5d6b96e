"""The deep fuzz run's counts: ``results/fuzz/*-deep.json`` into the docs' table and data file.

Each deep fuzz test (``python -m pytest -m slow -k deep tests/test_fuzz_*.py``) leaves one
``results/fuzz/<entry>-deep.json`` (:mod:`tests.fuzz_tally`). This script reads them all and
writes ``docs/data/fuzz_deep.json`` (the files' rows, one per entry point) and the table
between ``<!-- deep-counts:start -->`` and ``<!-- deep-counts:end -->`` of
``docs/reliability.md``, so the figures in the docs are the files' own.

    python scripts/fuzz_counts.py [--results results/fuzz] [--docs docs]

Exits 1 (after writing) if some entry point has a wrong result, a hang, a crash (a file left
unfinished) or fewer inputs than its target (10,000; the CLI's bench vectors a third of it).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from agri_gym.files import atomic_write_text

#: The deep profile's target per entry point (tests/conftest.py; the CLI's bench vectors run a
#: real benchmark each, so a third).
TARGET = 10_000
TARGETS = {"cli bench": TARGET // 3}
ORDER = (
    "score_tour", "score_tour (energy)", "DroneSpec", "DroneSpec (energy)", "RotorModel",
    "Field", "Field.rectangle", "Field.from_ascii", "gym.make", "env.reset", "env.step",
    "planners.make", "planner.plan", "planners.split", "FleetSpec", "score_fleet",
    "read_features", "read_boundary", "read_field", "field_from_polygon", "cli plan", "cli bench",
)  # fmt: skip
START, END = "<!-- deep-counts:start -->", "<!-- deep-counts:end -->"


def load(results: Path) -> list[dict[str, Any]]:
    """Every deep row, in the docs' order (unknown entry points last, by name)."""
    rows = [json.loads(p.read_text()) for p in sorted(results.glob("*-deep.json"))]
    rank = {name: i for i, name in enumerate(ORDER)}
    return sorted(rows, key=lambda r: (rank.get(r["entry"], len(ORDER)), r["entry"]))


def verdict(row: dict[str, Any]) -> str:
    """``""`` when the row meets the goal, else what it misses."""
    target = TARGETS.get(row["entry"], TARGET)
    misses = []
    if not row.get("finished"):
        misses.append("crash or killed (file left unfinished)")
    if row["wrong"]:
        misses.append(f"{row['wrong']} wrong")
    if row["hangs"]:
        misses.append(f"{row['hangs']} hang(s)")
    if row["inputs"] < target:
        misses.append(f"{row['inputs']:,} of {target:,} inputs")
    return "; ".join(misses)


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of the rows."""
    out = [
        "| entry point | inputs run (of target) | refused (ValueError / TypeError) | valid results "
        "| wrong | hangs | crashes | seconds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        target = TARGETS.get(r["entry"], TARGET)
        outcomes = r.get("outcomes", {})
        cli = r["entry"].startswith("cli ")
        if cli:
            refused = ", ".join(f"{k}: {v:,}" for k, v in outcomes.items() if k != "exit 0")
            valid = f"exit 0: {outcomes.get('exit 0', 0):,}"
        else:
            refused = f"{outcomes.get('ValueError', 0):,} / {outcomes.get('TypeError', 0):,}"
            valid = ", ".join(
                f"{k}: {v:,}"
                for k, v in outcomes.items()
                if k not in ("ValueError", "TypeError", "wrong", "hang")
            )
        stop = " (time budget)" if r.get("stopped_by_budget") else ""
        crashes = 0 if r.get("finished") else 1
        out.append(
            f"| `{r['entry']}` | {r['inputs']:,} of {target:,}{stop} | {refused or '-'} | "
            f"{valid or '-'} | {r['wrong']} | {r['hangs']} | {crashes} | {r['seconds']:,.0f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Write the data file and the docs' table; 1 if some entry point misses the goal."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=Path("results/fuzz"))
    ap.add_argument("--docs", type=Path, default=Path("docs"))
    args = ap.parse_args(argv)
    rows = load(args.results)
    if not rows:
        print(f"no *-deep.json under {args.results}: run the deep profile first", file=sys.stderr)
        return 2
    atomic_write_text(args.docs / "data" / "fuzz_deep.json", json.dumps(rows, indent=1) + "\n")
    doc = args.docs / "reliability.md"
    text = doc.read_text()
    pattern = re.compile(re.escape(START) + ".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        print(f"{doc} has no {START} ... {END} block", file=sys.stderr)
        return 2
    total = sum(r["inputs"] for r in rows)
    counts = {k: sum(r[k] for r in rows) for k in ("wrong", "hangs")}
    crashes = sum(not r.get("finished") for r in rows)
    block = (
        f"{START}\n{table(rows)}\n\n"
        "For the CLI, refused = exit 1 or 2 (one line on stderr, no traceback, no file left) and "
        "valid = exit 0; the bench target is a third of 10,000 (each vector may run a real "
        "benchmark). Refused / valid count examples, not distinct inputs: hypothesis may draw "
        "one twice. Written by `python scripts/fuzz_counts.py` from the run's own files (also "
        "in `docs/data/fuzz_deep.json`).\n\n"
        f"Total: {total:,} inputs over {len(rows)} entry points; {counts['wrong']} wrong, "
        f"{counts['hangs']} hangs, {crashes} crashes (unfinished tallies).\n{END}"
    )
    atomic_write_text(doc, pattern.sub(lambda _m: block, text))
    missed = [(r["entry"], verdict(r)) for r in rows if verdict(r)]
    print(f"{len(rows)} entry points, {total:,} inputs, wrote {doc} and fuzz_deep.json")
    for entry, why in missed:
        print(f"  {entry}: {why}")
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
