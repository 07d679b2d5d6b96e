"""The benchmark runner: instances x planners x seeds -> one scored row per run.

Every row's flight time comes from :func:`agri_gym.score_tour` applied to the tour the planner
returned (a planner's own claims are never used), and its gap is measured against a reference
computed once per instance and cached next to the rows:

* ``exact``: the exact planner's tour, when it proves optimality within its time limit;
* ``rectangle``: a full rectangle flown from a corner has the known optimum ``(n - 1) w / v``
  (a serpentine meets the MST lower bound, so nothing can beat it);
* ``lkh``: the LKH tour (best known, not proven);
* ``mst-bound``: no tour reference was available; the gap is then against the MST lower bound
  and over-states the true gap.

Any reference equal to the MST lower bound is proven optimal, whoever found it.

Results live in ``<results>/<run>/``: ``rows.jsonl`` is the append-only source of truth (one
whole JSON line per finished run, flushed and fsynced, so Ctrl-C keeps every finished row and a
rerun with the same arguments skips them), ``references.jsonl`` caches the references, and
``rows.csv`` / ``summary.json`` are rewritten atomically at the end. Figures and tables are
drawn from ``rows.jsonl`` only (:mod:`planners.figures`).

Timing honesty: each worker builds each planner once and warms it up on a 3x3 field before
its first timed run (imports, numba JIT, weight loading are one-off costs, not per-plan
ones). The default is one worker, because planners that use both cores (the local engine) are
slowed by a neighbour; ``--workers 2`` halves the wall time of a run at that cost.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from agri_gym.field import CellKind, Field

__all__ = [
    "EXECUTORS",
    "PAPER_SEED",
    "ROW_FIELDS",
    "TIMING_FIELDS",
    "BenchConfig",
    "BenchInterrupted",
    "BenchOutcome",
    "Instance",
    "PlannerSpec",
    "Reference",
    "Task",
    "atomic_write_text",
    "compute_reference",
    "default_specs",
    "estimate_seconds",
    "execute",
    "fingerprint",
    "latest_rows",
    "make_tasks",
    "optional_specs",
    "override_params",
    "read_rows",
    "resolve_instances",
    "resolve_specs",
    "run_bench",
]

#: The paper's SA seed; the default seeds start there.
PAPER_SEED = 25
DEFAULT_SEEDS: tuple[int, ...] = (25, 26, 27, 28, 29)
QUICK_SEEDS: tuple[int, ...] = (25, 26)
#: The two irregular fields of ``--quick`` (obstacles + a non-corner start; a free track).
QUICK_IRREGULAR: tuple[str, ...] = ("orchard-5x5", "track-5x6")
EXECUTORS: tuple[str, ...] = ("process", "ray", "serial")
#: Row fields that legitimately differ between two runs of the same task (a planner's own
#: ``info`` may hold timings too, e.g. the QUBO build time).
TIMING_FIELDS: tuple[str, ...] = ("wall_time_s", "solver_time_s", "timestamp")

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
    "rows",
    "cols",
    "n_targets",
    "seed",
    "feasible",
    "valid",
    "flight_time_s",
    "reference_s",
    "reference",
    "reference_proven",
    "gap_pct",
    "lower_bound_s",
    "wall_time_s",
    "solver_time_s",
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

_REPO_ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------ specs
@dataclass(frozen=True)
class PlannerSpec:
    """One planner configuration of a benchmark: a label, a registry name and its params.

    Attributes:
        label: the name in rows, tables and figures (``"sa-quick"``); unique within a run.
        name: the :func:`planners.make` registry name (``"sa"``).
        params: constructor keyword arguments, as sorted ``(key, value)`` pairs (JSON values).
        setting: where the settings come from: ``paper`` (the paper's), ``quick`` (reduced for
            ``--quick``, see ``note``), ``project`` (not in the paper) or ``reference``.
        note: one line saying what differs from the paper, shown in the table.
        time_limit_s: passed to ``plan()``; ``None`` keeps the planner's default.
    """

    label: str
    name: str
    params: tuple[tuple[str, Any], ...] = ()
    setting: str = "project"
    note: str = ""
    time_limit_s: float | None = None

    @classmethod
    def of(
        cls,
        label: str,
        name: str,
        params: Mapping[str, Any] | None = None,
        *,
        setting: str = "project",
        note: str = "",
        time_limit_s: float | None = None,
    ) -> PlannerSpec:
        """Build a spec from a params mapping (sorted so the key does not depend on order)."""
        return cls(label, name, tuple(sorted((params or {}).items())), setting, note, time_limit_s)

    @property
    def config(self) -> dict[str, Any]:
        """What was asked for: the constructor params and the time limit."""
        return {"name": self.name, "params": dict(self.params), "time_limit_s": self.time_limit_s}

    @property
    def config_json(self) -> str:
        """The config as canonical JSON (part of every row's resume key)."""
        return json.dumps(self.config, sort_keys=True, default=str)

    def build(self) -> Any:
        """The planner object (imports the planner's module and its dependencies)."""
        import planners

        return planners.make(self.name, **dict(self.params))


def default_specs(*, quick: bool = False, amplify_token: bool | None = None) -> list[PlannerSpec]:
    """The default planner line-up: the paper's settings unless ``quick`` reduces them.

    ``amplify_token`` (default: whether ``AMPLIFY_TOKEN`` is set) adds the real Fixstars
    Amplify AE backend next to the local engine.
    """
    if amplify_token is None:
        amplify_token = bool(os.environ.get("AMPLIFY_TOKEN"))
    specs = [
        PlannerSpec.of(
            "qubo",
            "qubo",
            {"backend": "local"},
            setting="paper",
            note="local engine, L = 100 ms as the paper; penalty: the project's (feasible ground "
            "state), not A = lambda = 1",
        ),
        PlannerSpec.of(
            "qubo-paper-penalty",
            "qubo",
            {"backend": "local", "penalty": "paper"},
            setting="paper",
            note="local engine, L = 100 ms, A = lambda = 1 exactly as the paper",
        ),
    ]
    if amplify_token:
        specs.append(
            PlannerSpec.of(
                "qubo-ae",
                "qubo",
                {"backend": "amplify-ae"},
                setting="paper",
                note="Fixstars Amplify AE (cloud), L = 100 ms as the paper",
            )
        )
    if quick:
        specs += [
            PlannerSpec.of(
                "sa-quick",
                "sa",
                {"num_reads": 100},
                setting="quick",
                note="dwave-samplers SA, 100 reads (paper: 1000) to fit --quick",
            ),
            PlannerSpec.of(
                "ga-quick",
                "ga",
                {"generations": 100},
                setting="quick",
                note="pygad, pop 512, 10 parents, mutation 0.2, 100 generations (paper: 1000)",
            ),
        ]
    else:
        specs += [
            PlannerSpec.of(
                "sa", "sa", setting="paper", note="dwave-samplers SA, 1000 reads as the paper"
            ),
            PlannerSpec.of(
                "ga",
                "ga",
                setting="paper",
                note="pygad, pop 512, 10 parents, mutation 0.2, 1000 generations as the paper; "
                "order crossover + inversion (pygad's own operators: ga-pygad)",
            ),
        ]
    specs += [
        PlannerSpec.of("rl", "rl", setting="project", note="MaskablePPO policy (not in the paper)"),
        PlannerSpec.of("serpentine", "serpentine", setting="reference", note="boustrophedon"),
        PlannerSpec.of("greedy", "greedy", setting="reference", note="nearest neighbour"),
        PlannerSpec.of("exact", "exact", setting="reference", note="proven optimum"),
        PlannerSpec.of("lkh", "lkh", setting="reference", note="LKH (elkai)"),
    ]
    return specs


def optional_specs() -> list[PlannerSpec]:
    """Specs that are only run when asked for by label (too slow for the default line-up)."""
    return [
        PlannerSpec.of(
            "ga-pygad",
            "ga",
            {"operators": "pygad"},
            setting="paper",
            note="plain pygad as the paper (its crossover/mutation + duplicate repair); "
            "about 9 s per generation on 6x6 here, so 1000 generations take hours",
        )
    ]


def resolve_specs(
    tokens: Sequence[str] | None, *, quick: bool = False, amplify_token: bool | None = None
) -> list[PlannerSpec]:
    """Specs for ``--planners``: default labels (``sa-quick``) or registry names (``sa``).

    Raises:
        ValueError: an unknown planner name (the message lists the accepted ones).
    """
    import planners

    defaults = default_specs(quick=quick, amplify_token=amplify_token)
    if not tokens:
        return defaults
    by_label = {s.label: s for s in defaults}
    # every default label, whatever the mode, so "qubo-ae" or "sa-quick" can be asked for
    for spec in default_specs(quick=not quick, amplify_token=True) + optional_specs():
        by_label.setdefault(spec.label, spec)
    out: list[PlannerSpec] = []
    for token in tokens:
        token = token.strip()
        if token in by_label:
            spec = by_label[token]
        elif token in planners.available():
            spec = next((s for s in defaults if s.name == token), PlannerSpec.of(token, token))
        else:
            raise ValueError(
                f"unknown planner {token!r}; available: "
                f"{', '.join(sorted(set(by_label) | set(planners.available())))}"
            )
        if spec.label not in {s.label for s in out}:
            out.append(spec)
    return out


def override_params(
    specs: Sequence[PlannerSpec], overrides: Sequence[tuple[str, str, Any]]
) -> list[PlannerSpec]:
    """Apply ``--set LABEL.KEY=VALUE`` overrides; a changed spec is relabelled and flagged.

    ``LABEL`` is a spec label or a registry name (then every spec of that planner changes). The
    new label names the change (``sa[num_reads=300]``) so rows of different settings never mix
    in a table, and the setting becomes ``custom``.

    Raises:
        ValueError: an override names no planner in the run.
    """
    out = list(specs)
    for target, _key, _value in overrides:
        if not any(s.label == target or s.name == target for s in out):
            raise ValueError(
                f"--set {target}.…: no planner {target!r} in this run "
                f"(planners: {', '.join(s.label for s in out)})"
            )
    for k, spec in enumerate(out):
        mine = [(key, v) for t, key, v in overrides if t in (spec.label, spec.name)]
        if not mine:
            continue
        params = {**dict(spec.params), **dict(mine)}
        tag = ",".join(f"{key}={json.dumps(v, default=str)}" for key, v in mine)
        out[k] = PlannerSpec.of(
            f"{spec.label}[{tag}]",
            spec.name,
            params,
            setting="custom",
            note=f"{spec.note} (custom: {tag})",
            time_limit_s=spec.time_limit_s,
        )
    return out


# --------------------------------------------------------------------------- instances
@dataclass(frozen=True)
class Instance:
    """A benchmark field and the suite it belongs to (``paper``, ``irregular`` or ``custom``)."""

    name: str
    suite: str
    field: Field

    @property
    def fingerprint(self) -> str:
        """A short hash of the field itself (so a renamed or redrawn field is not confused)."""
        return fingerprint(self.field)


def fingerprint(fld: Field) -> str:
    """12 hex digits identifying a field's cells, start, cell width and drone speed."""
    text = f"{fld.to_ascii()}|{fld.cell_width_m!r}|{fld.drone.speed_mps!r}"
    return hashlib.sha1(text.encode()).hexdigest()[:12]


_SIZE_LIKE = re.compile(r"^\s*\d*\s*[xX]\s*\d*\s*$")


def _looks_like_size(token: str) -> bool:
    return bool(_SIZE_LIKE.match(token))


def field_from_token(token: str) -> Instance:
    """One field from a CLI token: a size (``6x6``), a suite name or an ASCII drawing file.

    Raises:
        ValueError: a malformed size, an unreadable or malformed file, or an unknown name.
    """
    from agri_gym.generators import irregular_suite, parse_size

    token = token.strip()
    if _looks_like_size(token):
        rows, cols = parse_size(token)
        name = f"{rows}x{cols}"
        suite_name = "paper" if (rows, cols) in _paper_sizes() else "custom"
        return Instance(name, suite_name, Field.rectangle(rows, cols, name=name))
    suite = {f.name: f for f in irregular_suite()}
    if token in suite:
        return Instance(token, "irregular", suite[token])
    path = Path(token)
    if path.is_file():
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot read field file {token!r}: {exc}") from None
        try:
            fld = Field.from_ascii(text, name=path.stem)
        except ValueError as exc:
            raise ValueError(f"field file {token!r}: {exc}") from None
        return Instance(path.stem, "custom", fld)
    raise ValueError(
        f"unknown instance {token!r}: use 'paper', 'irregular', a size like '6x6', an irregular "
        f"suite name ({', '.join(suite)}) or the path of an ASCII field file"
    )


def _paper_sizes() -> tuple[tuple[int, int], ...]:
    from agri_gym.generators import PAPER_SIZES

    return PAPER_SIZES


def resolve_instances(tokens: Sequence[str] | None, *, quick: bool = False) -> list[Instance]:
    """Instances for ``--instances``: ``paper``, ``irregular``, sizes, suite names or files.

    The default is every paper rectangle and the whole irregular suite (``--quick``: the paper
    rectangles and two irregular fields).
    """
    from agri_gym.generators import irregular_suite, paper_instances

    if not tokens:
        tokens = ["paper", *QUICK_IRREGULAR] if quick else ["paper", "irregular"]
    out: list[Instance] = []
    for token in tokens:
        token = token.strip()
        if token == "paper":
            found = [Instance(f.name, "paper", f) for f in paper_instances()]
        elif token == "irregular":
            found = [Instance(f.name, "irregular", f) for f in irregular_suite()]
        else:
            found = [field_from_token(token)]
        for inst in found:
            same = next((o for o in out if o.name == inst.name), None)
            if same is None:
                out.append(inst)
            elif same.fingerprint != inst.fingerprint:
                raise ValueError(
                    f"two different fields are both named {inst.name!r}; rename one file"
                )
    return out


# -------------------------------------------------------------------------- references
@dataclass(frozen=True)
class Reference:
    """The reference flight time of an instance, what gave it and whether it is proven optimal."""

    instance: str
    fingerprint: str
    reference_s: float
    reference: str
    proven: bool
    lower_bound_s: float
    candidates: Mapping[str, Any] = field(default_factory=dict)
    time_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (the references.jsonl line)."""
        return {
            "instance": self.instance,
            "fingerprint": self.fingerprint,
            "reference_s": self.reference_s,
            "reference": self.reference,
            "proven": self.proven,
            "lower_bound_s": self.lower_bound_s,
            "candidates": dict(self.candidates),
            "time_s": self.time_s,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Reference:
        """Inverse of :meth:`to_json`."""
        return cls(
            instance=str(data["instance"]),
            fingerprint=str(data["fingerprint"]),
            reference_s=float(data["reference_s"]),
            reference=str(data["reference"]),
            proven=bool(data["proven"]),
            lower_bound_s=float(data["lower_bound_s"]),
            candidates=dict(data.get("candidates", {})),
            time_s=float(data.get("time_s", 0.0)),
        )


def _is_corner_rectangle(fld: Field) -> bool:
    if any(k is not CellKind.TARGET for k in fld.kinds):
        return False
    r, c = fld.rc(fld.start)
    return r in (0, fld.rows - 1) and c in (0, fld.cols - 1)


def _proved_optimal(info: Mapping[str, Any]) -> bool:
    for key in ("optimal", "proven_optimal", "proven"):
        if key in info:
            return bool(info[key])
    status = str(info.get("status", "")).lower()
    return status in ("optimal", "proven")


# Reference solvers in order of preference when they tie.
_REFERENCE_ORDER = ("exact", "rectangle", "lkh")


def compute_reference(
    instance: Instance, *, exact_time_limit_s: float = 60.0, seed: int = 0
) -> Reference:
    """The instance's reference tour time: the best of exact, the rectangle optimum and LKH.

    A solver that is not installed or fails on the field is skipped (its error is recorded in
    ``candidates``).
    """
    from agri_gym.tour import lower_bound_s, score_tour

    t0 = time.perf_counter()
    fld = instance.field
    lower = lower_bound_s(fld)
    candidates: dict[str, Any] = {}
    proven: dict[str, bool] = {}
    values: dict[str, float] = {}
    if _is_corner_rectangle(fld):
        values["rectangle"] = (fld.n_targets - 1) * fld.cell_width_m / fld.drone.speed_mps
        proven["rectangle"] = True
        candidates["rectangle"] = {"flight_time_s": values["rectangle"]}
    for name, limit in (("exact", exact_time_limit_s), ("lkh", None)):
        try:
            import planners

            result = planners.make(name).plan(fld, seed=seed, time_limit_s=limit)
        except Exception as exc:  # a missing or failing reference is skipped, not fatal
            candidates[name] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        score = score_tour(fld, result.tour) if result.tour else None
        if score is None or not score.valid:
            candidates[name] = {"error": "no valid tour", "feasible": False}
            continue
        values[name] = score.flight_time_s
        proven[name] = name == "exact" and _proved_optimal(result.info)
        candidates[name] = {
            "flight_time_s": score.flight_time_s,
            "proven": proven[name],
            "wall_time_s": result.wall_time_s,
        }
    if not values:
        return Reference(
            instance.name,
            instance.fingerprint,
            lower,
            "mst-bound",
            False,
            lower,
            candidates,
            time.perf_counter() - t0,
        )
    best = min(values.values())
    tied = [n for n in _REFERENCE_ORDER if n in values and math.isclose(values[n], best)]
    is_proven = any(proven[n] for n in tied) or math.isclose(best, lower, rel_tol=1e-9)
    chosen = next((n for n in tied if proven[n]), tied[0])
    return Reference(
        instance.name,
        instance.fingerprint,
        best,
        chosen,
        is_proven,
        lower,
        candidates,
        time.perf_counter() - t0,
    )


# ------------------------------------------------------------------------------- tasks
@dataclass(frozen=True)
class Task:
    """One run: a planner spec on an instance with a seed."""

    spec: PlannerSpec
    instance: Instance
    seed: int

    @property
    def key(self) -> str:
        """The resume key: planner label + requested config + instance (and its hash) + seed."""
        return "|".join(
            (
                self.spec.label,
                self.spec.config_json,
                self.instance.name,
                self.instance.fingerprint,
                str(self.seed),
            )
        )


def make_tasks(
    specs: Iterable[PlannerSpec], instances: Iterable[Instance], seeds: Iterable[int]
) -> list[Task]:
    """Every (instance, planner, seed) combination, in a fixed order."""
    seeds = tuple(seeds)
    specs = tuple(specs)
    return [Task(s, inst, seed) for inst in instances for s in specs for seed in seeds]


# Per worker process: built planners and the specs already warmed up.
_PLANNERS: dict[str, Any] = {}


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


def execute(task: Task) -> dict[str, Any]:
    """Run one task (in a worker); returns the raw outcome, scored later by the parent.

    Never raises for a planner failure: the error is returned in the outcome.
    """
    spec = task.spec
    out: dict[str, Any] = {
        "key": task.key,
        "tour": [],
        "feasible": False,
        "params": {},
        "info": {},
        "wall_time_s": None,
        "solver_time_s": None,
        "error": "",
    }
    try:
        planner = _PLANNERS.get(spec.config_json)
        if planner is None:
            planner = spec.build()
            # untimed warm-up (imports, JIT, weights); the timed run reports any real problem
            with contextlib.suppress(Exception):
                planner.plan(Field.rectangle(3, 3), seed=0, time_limit_s=spec.time_limit_s)
            _PLANNERS[spec.config_json] = planner
        result = planner.plan(task.instance.field, seed=task.seed, time_limit_s=spec.time_limit_s)
    except Exception as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
        return out
    info = dict(result.info)
    out["tour"] = [int(c) for c in result.tour]
    out["feasible"] = bool(info.get("feasible", False)) and bool(result.tour)
    out["params"] = _json_safe(info.pop("params", {}))
    out["info"] = _json_safe(
        {k: v for k, v in info.items() if isinstance(v, (bool, int, float, str)) or v is None}
    )
    out["wall_time_s"] = float(result.wall_time_s)
    out["solver_time_s"] = float(result.solver_time_s)
    return out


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
    valid = False
    if tour:
        score = score_tour(fld, tour)
        valid = score.valid
        flight = _finite_or_none(score.flight_time_s)
        problems = list(score.problems)
    else:
        problems = ["no tour" + (" (planner error)" if outcome.get("error") else "")]
    gap = None
    if valid and flight is not None and reference.reference_s > 0:
        gap = 100.0 * (flight - reference.reference_s) / reference.reference_s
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
        "rows": fld.rows,
        "cols": fld.cols,
        "n_targets": fld.n_targets,
        "seed": task.seed,
        "feasible": bool(outcome.get("feasible", False)),
        "valid": valid,
        "flight_time_s": flight,
        "reference_s": reference.reference_s,
        "reference": reference.reference,
        "reference_proven": reference.proven,
        "gap_pct": gap,
        "lower_bound_s": reference.lower_bound_s,
        "wall_time_s": outcome.get("wall_time_s"),
        "solver_time_s": outcome.get("solver_time_s"),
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


def git_revision(root: Path = _REPO_ROOT) -> str:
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


# ---------------------------------------------------------------------------- estimate
def estimate_seconds(spec: PlannerSpec, fld: Field) -> float:
    """A rough wall-time estimate of one run on this 2-core machine (for the start banner).

    Crude per-planner cost models calibrated on a few runs here; good to a factor of ~2.
    """
    n = fld.n_targets
    params = dict(spec.params)
    if spec.name == "qubo":
        limit = spec.time_limit_s or float(params.get("time_limit_s", 0.1))
        return limit + 0.1 + 2e-6 * n**3
    if spec.name == "sa":
        # dwave SA: reads x sweeps x (n - 1)^2 spins; 100 reads on 6x6 took 3.6 s here
        reads = int(params.get("num_reads", 1000))
        return 0.05 + reads * (n - 1) ** 2 * 2.8e-5
    if spec.name == "ga":
        # pygad's per-generation overhead dominates; 100 generations on 6x6 took 1.2 s here
        gens = int(params.get("generations", 1000))
        if params.get("operators") == "pygad":  # pygad's duplicate repair: ~9 s/gen on 6x6
            return 0.1 + gens * 1.5e-3 * n**2.4
        return 0.1 + gens * (6.5e-3 + 1.5e-4 * n)
    if spec.name == "exact":
        return 0.005 * n + 1e-4 * n**2
    if spec.name == "rl":
        return 0.05 + 0.002 * n
    return 0.005 + 1e-3 * n


# ------------------------------------------------------------------------------- runner
@dataclass(frozen=True)
class BenchConfig:
    """Everything one ``agri-spray bench`` invocation needs."""

    run_name: str
    results_dir: Path
    specs: tuple[PlannerSpec, ...]
    instances: tuple[Instance, ...]
    seeds: tuple[int, ...]
    executor: str = "process"
    workers: int = 1
    address: str | None = None
    progress: bool = True
    exact_time_limit_s: float = 60.0

    def __post_init__(self) -> None:
        if self.executor not in EXECUTORS:
            raise ValueError(f"unknown executor {self.executor!r}; use one of {EXECUTORS}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"workers must be a positive int, got {self.workers!r}")
        if not self.specs:
            raise ValueError("no planners to run")
        if not self.instances:
            raise ValueError("no instances to run")
        if not self.seeds or any(
            isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds
        ):
            raise ValueError(f"seeds must be non-negative ints, got {self.seeds!r}")
        labels = [s.label for s in self.specs]
        if len(set(labels)) != len(labels):
            raise ValueError(f"planner labels must be unique, got {labels}")
        names = [i.name for i in self.instances]
        if len(set(names)) != len(names):
            raise ValueError(f"instance names must be unique, got {names}")
        if (
            not self.run_name
            or any(c in self.run_name for c in "/\\\0")
            or self.run_name in (".", "..")
        ):
            raise ValueError(f"invalid run name {self.run_name!r}")

    @property
    def run_dir(self) -> Path:
        """``<results>/<run>``."""
        return Path(self.results_dir) / self.run_name


@dataclass(frozen=True)
class BenchOutcome:
    """What a finished run did."""

    run_dir: Path
    rows: tuple[Mapping[str, Any], ...]
    n_new: int
    n_skipped: int
    wall_s: float


class BenchInterrupted(Exception):
    """Ctrl-C during a run: every finished row is in the results file."""

    def __init__(self, run_dir: Path, n_kept: int) -> None:
        super().__init__(f"interrupted: {n_kept} rows kept in {run_dir / 'rows.jsonl'}")
        self.run_dir = run_dir
        self.n_kept = n_kept


def _iter_process(tasks: Sequence[Task], workers: int) -> Iterator[tuple[Task, dict[str, Any]]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: the parent may hold threads (ray, torch, numba) that fork would copy
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_ignore_sigint,
    )
    finished = False
    try:
        futures = {pool.submit(execute, t): t for t in tasks}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
        finished = True
    finally:
        if not finished:
            # Ctrl-C or an error: stop the run in flight now rather than wait for it
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
        pool.shutdown(wait=finished, cancel_futures=True)


def _ignore_sigint() -> None:
    # The parent handles Ctrl-C (it keeps the finished rows and stops the workers); workers
    # dying of their own KeyboardInterrupt would only print tracebacks.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _iter_ray(
    tasks: Sequence[Task], workers: int, address: str | None
) -> Iterator[tuple[Task, dict[str, Any]]]:
    # Ray 2.x starts workers at nice 15 by default, which starves them next to anything else.
    os.environ["RAY_worker_niceness"] = "0"  # noqa: SIM112 (Ray's own spelling)
    try:
        import ray
    except ImportError as exc:
        raise ValueError("--executor ray needs ray: pip install 'ray[default]'") from exc
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
            # a remote cluster's workers need this checkout's code, not whatever they have
            kwargs["runtime_env"] = {
                "py_modules": [str(_REPO_ROOT / "agri_gym"), str(_REPO_ROOT / "planners")],
                "env_vars": {"RAY_worker_niceness": "0"},
            }
        else:
            kwargs["num_cpus"] = workers
        try:
            ray.init(**kwargs)
        except Exception as exc:  # Ray raises several types; the user needs the one message
            where = f"the Ray cluster at {address!r}" if address else "a local Ray"
            raise ValueError(f"cannot start {where}: {type(exc).__name__}: {exc}") from None
    try:
        remote = ray.remote(num_cpus=1)(execute)
        pending = {remote.remote(t): t for t in tasks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                yield pending.pop(ref), ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()


def _iter_serial(tasks: Sequence[Task]) -> Iterator[tuple[Task, dict[str, Any]]]:
    for t in tasks:
        yield t, execute(t)


def _load_references(log: _JsonlLog, instances: Sequence[Instance]) -> dict[str, Reference]:
    wanted = {(i.name, i.fingerprint) for i in instances}
    out: dict[str, Reference] = {}
    for rec in log.records:
        try:
            ref = Reference.from_json(rec)
        except (KeyError, TypeError, ValueError):
            continue
        if (ref.instance, ref.fingerprint) in wanted:
            out[ref.instance] = ref
    return out


def run_bench(config: BenchConfig, *, log: Callable[[str], None] | None = None) -> BenchOutcome:
    """Run every task not already in the results file, appending each row as it finishes.

    Raises:
        ValueError: the results folder is not writable.
        BenchInterrupted: on Ctrl-C (finished rows are kept; rerun to resume).
    """
    say = log or (lambda msg: print(msg, file=sys.stderr))
    t0 = time.perf_counter()
    run_dir = config.run_dir
    check_writable(run_dir)
    rows_log = _JsonlLog(run_dir / "rows.jsonl")
    refs_log = _JsonlLog(run_dir / "references.jsonl")

    tasks = make_tasks(config.specs, config.instances, config.seeds)
    # A row whose planner raised (a missing dependency, weights not yet trained) is run again:
    # resuming should pick up a fix. Infeasible results are finished rows like any other.
    done_keys = {r.get("key") for r in latest_rows(rows_log.records) if not r.get("error")}
    todo = [t for t in tasks if t.key not in done_keys]
    skipped = len(tasks) - len(todo)
    if skipped:
        say(f"resuming: {skipped} of {len(tasks)} rows already in {rows_log.path}")

    references = _load_references(refs_log, config.instances)
    needed = [i for i in config.instances if i.name not in references]
    if needed and todo:
        say(f"computing references for {len(needed)} instance(s) (cached in references.jsonl)")
        for inst in needed:
            try:
                ref = compute_reference(inst, exact_time_limit_s=config.exact_time_limit_s)
            except KeyboardInterrupt:
                raise BenchInterrupted(run_dir, len(latest_rows(rows_log.records))) from None
            refs_log.append(ref.to_json())
            references[inst.name] = ref
            proof = (
                "proven"
                if ref.proven
                else ("lower bound only" if ref.reference == "mst-bound" else "best known")
            )
            say(f"  {inst.name}: {ref.reference_s:.3f} s ({ref.reference}, {proof})")

    versions_now = versions()
    rev = git_revision()
    new = 0
    if todo:
        if config.executor == "process":
            stream = _iter_process(todo, config.workers)
        elif config.executor == "ray":
            stream = _iter_ray(todo, config.workers, config.address)
        else:
            stream = _iter_serial(todo)
        bar = _progress(len(todo), config.progress)
        errors_seen: set[tuple[str, str]] = set()  # each distinct error is shown once
        try:
            for task, outcome in stream:
                row = make_row(
                    task,
                    outcome,
                    references[task.instance.name],
                    run=config.run_name,
                    versions=versions_now,
                    git_rev=rev,
                )
                rows_log.append(row)
                new += 1
                bar.update(1)
                error = outcome.get("error")
                if error and (task.spec.label, error) not in errors_seen:
                    errors_seen.add((task.spec.label, error))
                    bar.write(f"  {task.spec.label} on {task.instance.name}: {error}")
        except KeyboardInterrupt:
            bar.close()
            raise BenchInterrupted(run_dir, len(latest_rows(rows_log.records))) from None
        finally:
            close = getattr(stream, "close", None)
            if close is not None:
                close()
        bar.close()

    wanted = {t.key: k for k, t in enumerate(tasks)}
    latest = latest_rows(rows_log.records)
    rows = sorted((r for r in latest if r.get("key") in wanted), key=lambda r: wanted[r["key"]])
    atomic_write_text(run_dir / "rows.csv", rows_to_csv(latest))
    summary = {
        "run": config.run_name,
        "rows": len(latest),
        "this_run_rows": len(rows),
        "new_rows": new,
        "skipped_rows": skipped,
        "executor": config.executor,
        "workers": config.workers,
        "seeds": list(config.seeds),
        "planners": [
            {"label": s.label, "config": s.config, "setting": s.setting, "note": s.note}
            for s in config.specs
        ],
        "instances": [
            {
                "name": i.name,
                "suite": i.suite,
                "fingerprint": i.fingerprint,
                "field": i.field.to_ascii(),
            }
            for i in config.instances
        ],
        "references": {k: v.to_json() for k, v in references.items()},
        "versions": versions_now,
        "git_rev": rev,
        "wall_s": time.perf_counter() - t0,
        "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2, default=str) + "\n")
    return BenchOutcome(run_dir, tuple(rows), new, skipped, time.perf_counter() - t0)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def write(self, msg: str) -> None:
        print(msg, file=sys.stderr)

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, unit="run", desc="bench", file=sys.stderr, dynamic_ncols=True)
