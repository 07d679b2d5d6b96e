"""Rows: scoring an outcome into a row, provenance, and the JSONL / CSV files they live in."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import subprocess
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from planners.bench.executors import Task
    from planners.bench.references import Reference

#: Row fields that legitimately differ between two runs of the same task (a planner's own
#: ``info`` may hold timings too, e.g. the QUBO build time).
TIMING_FIELDS: tuple[str, ...] = (
    "wall_time_s",
    "solver_time_s",
    "peak_rss_mb",
    "rss_before_mb",
    "timestamp",
)

ROW_FIELDS: tuple[str, ...] = (
    "key",
    "run",
    "planner",
    "planner_name",
    "setting",
    "note",
    "config",
    "params",
    "instance",
    "suite",
    "motion",
    "rows",
    "cols",
    "n_targets",
    "seed",
    "feasible",
    "valid",
    "flight_time_s",
    "mission_time_s",
    "sorties",
    "reference_s",
    "reference",
    "reference_proven",
    "gap_pct",
    "lower_bound_s",
    "wall_time_s",
    "solver_time_s",
    "peak_rss_mb",
    "rss_before_mb",
    "memory_source",
    "problems",
    "error",
    "tour",
    "info",
    "versions",
    "git_rev",
    "timestamp",
)

# Distributions whose versions go into every row, when installed (looked up without importing).
_VERSIONED = (
    "numpy",
    "scipy",
    "gymnasium",
    "amplify",
    "dwave-samplers",
    "dimod",
    "numba",
    "pygad",
    "torch",
    "stable-baselines3",
    "sb3-contrib",
    "ortools",
    "elkai",
    "ray",
    "agrispray",
)

REPO_ROOT = Path(__file__).resolve().parents[2]


def _json_safe(value: Any) -> Any:
    """A JSON-ready copy of ``value``: non-finite floats become None, unknown objects str."""
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, bool):
        return bool(value)
    if isinstance(value, int):
        return int(value)
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:  # a numpy scalar
        return _json_safe(value.item())
    if hasattr(value, "tolist"):  # a numpy array
        return _json_safe(value.tolist())
    return str(value)


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def make_row(
    task: Task,
    outcome: Mapping[str, Any],
    reference: Reference,
    *,
    run: str,
    versions: Mapping[str, str],
    git_rev: str,
) -> dict[str, Any]:
    """Score a task's outcome with the one scorer and build its row."""
    from agri_gym.tour import score_tour

    fld = task.instance.field
    tour = list(outcome["tour"])
    problems: list[str] = []
    flight: float | None = None
    mission: float | None = None
    sorties: int | None = None
    valid = False
    if tour:
        score = score_tour(fld, tour)
        valid = score.valid
        flight = _finite_or_none(score.flight_time_s)
        # the benchmark ranks by mission time (flight time when nothing is limited)
        mission = _finite_or_none(score.mission_time_s)
        sorties = int(score.sorties)
        problems = list(score.problems)
    else:
        problems = ["no tour" + (" (planner error)" if outcome.get("error") else "")]
    gap = None
    if valid and mission is not None and reference.reference_s > 0:
        gap = 100.0 * (mission - reference.reference_s) / reference.reference_s
    row = {
        "key": task.key,
        "run": run,
        "planner": task.spec.label,
        "planner_name": task.spec.name,
        "setting": task.spec.setting,
        "note": task.spec.note,
        "config": task.spec.config,
        "params": outcome.get("params", {}),
        "instance": task.instance.name,
        "suite": task.instance.suite,
        "motion": task.instance.motion,
        "rows": fld.rows,
        "cols": fld.cols,
        "n_targets": fld.n_targets,
        "seed": task.seed,
        "feasible": bool(outcome.get("feasible", False)),
        "valid": valid,
        "flight_time_s": flight,
        "mission_time_s": mission,
        "sorties": sorties,
        "reference_s": reference.reference_s,
        "reference": reference.reference,
        "reference_proven": reference.proven,
        "gap_pct": gap,
        "lower_bound_s": reference.lower_bound_s,
        "wall_time_s": outcome.get("wall_time_s"),
        "solver_time_s": outcome.get("solver_time_s"),
        "peak_rss_mb": outcome.get("peak_rss_mb"),
        "rss_before_mb": outcome.get("rss_before_mb"),
        "memory_source": outcome.get("memory_source", ""),
        "problems": problems,
        "error": outcome.get("error", ""),
        "tour": tour,
        "info": outcome.get("info", {}),
        "versions": dict(versions),
        "git_rev": git_rev,
        "timestamp": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    return row


# ------------------------------------------------------------------------- provenance
def versions() -> dict[str, str]:
    """Python, platform and every installed benchmark dependency's version (no imports)."""
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in _VERSIONED:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return out


def git_revision(root: Path = REPO_ROOT) -> str:
    """The checkout's commit (12 digits), with ``-dirty`` if there are local changes."""

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()

    try:
        rev = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return rev + ("-dirty" if dirty else "")


# ------------------------------------------------------------------------------ files
def atomic_write_text(path: Path, text: str) -> Path:
    """Write a file via a temp file in the same folder and a rename: never half-written."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _read_jsonl(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The whole lines of a JSONL file and the byte length they span (a torn tail is not)."""
    if not path.exists():
        return [], 0
    data = path.read_bytes()
    rows: list[dict[str, Any]] = []
    good = 0
    for line in io.BytesIO(data):
        if not line.endswith(b"\n"):
            break  # a line torn by a crash mid-write
        try:
            rows.append(json.loads(line))
        except ValueError:
            break
        good += len(line)
    return rows, good


def latest_rows(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per key, the last one written (a re-run errored row supersedes the old one)."""
    out: dict[Any, dict[str, Any]] = {}
    for r in rows:
        out.pop(r.get("key"), None)  # re-insert so the order is that of the last write
        out[r.get("key")] = dict(r)
    return list(out.values())


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The finished rows of a ``rows.jsonl`` file (or of its run folder), one per key."""
    path = Path(path)
    if path.is_dir():
        path = path / "rows.jsonl"
    if not path.exists():
        raise ValueError(f"no results file at {path}")
    return latest_rows(_read_jsonl(path)[0])


class _JsonlLog:
    """An append-only JSONL file: each record is one whole line, flushed and fsynced."""

    def __init__(self, path: Path) -> None:
        self.path = path
        rows, good = _read_jsonl(path)
        if path.exists() and good != path.stat().st_size:
            with open(path, "r+b") as fh:  # drop a torn last line left by a crash
                fh.truncate(good)
        self.records = rows

    def append(self, record: Mapping[str, Any]) -> None:
        line = (json.dumps(record, allow_nan=False, default=str) + "\n").encode()
        # one write() of a whole line on an O_APPEND descriptor: no interleaved half rows
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)
            os.fsync(fd)
        finally:
            os.close(fd)
        self.records.append(dict(record))


def _csv_cell(value: Any) -> Any:
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, sort_keys=True, default=str)
    return "" if value is None else value


def rows_to_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """The rows as CSV text (nested values as JSON)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(ROW_FIELDS), extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_cell(row.get(k)) for k in ROW_FIELDS})
    return buf.getvalue()


def check_writable(folder: Path) -> None:
    """Make ``folder`` (and parents) and prove a file can be created there.

    Raises:
        ValueError: the folder cannot be made or written to (the message says why).
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-probe.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(
            f"cannot write to the results folder {folder}: {exc.strerror or exc}"
        ) from None
