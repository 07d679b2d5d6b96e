"""The benchmark's files: JSON-safe values, the append-only JSONL log, CSV, provenance.

``rows.jsonl`` is the source of truth: one whole JSON line per finished run, appended with one
``write`` on an ``O_APPEND`` descriptor and fsynced (:func:`agri_gym.files.append_line`), so a
crash leaves at most a torn last line, which the next run drops. Everything rewritten whole
(CSV, summaries, tables) goes through the one atomic writer, :mod:`agri_gym.files`.
"""

from __future__ import annotations

import io
import json
import math
import os
import platform
import subprocess
import tempfile
from collections.abc import Iterable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from agri_gym.files import append_line, atomic_write_text

__all__ = [
    "REPO_ROOT",
    "JsonlLog",
    "atomic_write_text",
    "check_writable",
    "csv_cell",
    "emit_row",
    "git_revision",
    "json_safe",
    "latest_rows",
    "read_jsonl",
    "read_rows",
    "search_fields",
    "versions",
]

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


def json_safe(value: Any) -> Any:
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
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:  # a numpy scalar
        return json_safe(value.item())
    if hasattr(value, "tolist"):  # a numpy array
        return json_safe(value.tolist())
    return str(value)


# ------------------------------------------------------------------------- provenance
def versions() -> dict[str, str]:
    """Python, platform and every installed benchmark dependency's version (no imports)."""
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


def read_jsonl(path: Path) -> tuple[list[dict[str, Any]], int]:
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
    return latest_rows(read_jsonl(path)[0])


def search_fields(result: Any) -> dict[str, Any]:
    """What a plan's result says of its own search, for a benchmark row.

    Its ``wall_time_s`` (``plan_wall_s``, the contract's), the ``best``, ``rollouts``,
    ``resplit`` and ``kicks`` of its ``info`` (``None`` where absent) and the machine's
    one-minute load.
    """
    info = result.info
    return {
        "plan_wall_s": round(float(result.wall_time_s), 2),
        **{key: info.get(key) for key in ("best", "rollouts", "resplit", "kicks")},
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }


def emit_row(row: Mapping[str, Any], out: str | Path | None) -> None:
    """Print ``row`` as one JSON line and append it to ``out`` (a JSONL file) where given."""
    line = json.dumps(row, default=str)
    print(line, flush=True)
    if out is not None:
        append_line(out, line)


class JsonlLog:
    """An append-only JSONL file: each record is one whole line, flushed and fsynced."""

    def __init__(self, path: Path) -> None:
        self.path = path
        rows, good = read_jsonl(path)
        if path.exists() and good != path.stat().st_size:
            with open(path, "r+b") as fh:  # drop a torn last line left by a crash
                fh.truncate(good)
        self.records = rows

    def append(self, record: Mapping[str, Any]) -> None:
        """Append one record as a whole line, flushed to disk before returning."""
        # one write() of a whole line on an O_APPEND descriptor: no interleaved half rows
        append_line(self.path, json.dumps(record, allow_nan=False, default=str) + "\n")
        self.records.append(dict(record))


def csv_cell(value: Any) -> Any:
    """A row value as a CSV cell: nested values as canonical JSON, None as empty."""
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, sort_keys=True, default=str)
    return "" if value is None else value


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
