"""Planner specs: the line-up of a run, its seeds, ``--planners`` / ``--set`` and estimates."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import planners
from agri_gym.field import Field
from planners.base import default_budget_s
from planners.ga import SCALE_PARAMS

#: The paper's SA seed; the default seeds start there.
PAPER_SEED = 25
DEFAULT_SEEDS: tuple[int, ...] = (25, 26, 27, 28, 29)
QUICK_SEEDS: tuple[int, ...] = (25, 26)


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
        return planners.make(self.name, **dict(self.params))


def default_specs(*, quick: bool = False, amplify_token: bool | None = None) -> list[PlannerSpec]:
    """The default planner line-up: the paper's settings unless ``quick`` reduces them.

    The paper's planners run as the registry's labelled ``-paper`` variants
    (:data:`planners.VARIANTS`), so the paper-reproduction run keeps the paper's settings while
    ``planners.make(name)`` and ``--planners NAME`` give the project's best configuration.

    ``amplify_token`` (default: whether ``AMPLIFY_TOKEN`` is set) adds the real Fixstars
    Amplify AE backend next to the local engine.
    """
    if amplify_token is None:
        amplify_token = bool(os.environ.get("AMPLIFY_TOKEN"))
    # The paper's planners at the paper's settings: the labelled -paper variants of the
    # registry (planners.VARIANTS), so a registry name (--planners ga) stays the best default.
    specs = [
        PlannerSpec.of(
            "qubo-paper",
            "qubo-paper",
            {"backend": "local"},
            setting="paper",
            note="the single QUBO on the local engine, L = 100 ms as the paper; penalty: the "
            "project's (feasible ground state), not A = lambda = 1",
        ),
        PlannerSpec.of(
            "qubo-paper-penalty",
            "qubo-paper",
            {"backend": "local", "penalty": "paper"},
            setting="paper",
            note="local engine, L = 100 ms, A = lambda = 1 exactly as the paper",
        ),
    ]
    if amplify_token:
        specs.append(
            PlannerSpec.of(
                "qubo-ae",
                "qubo-paper",
                {"backend": "amplify-ae"},
                setting="paper",
                note="Fixstars Amplify AE (cloud), L = 100 ms as the paper",
            )
        )
    if quick:
        specs += [
            PlannerSpec.of(
                "sa-quick",
                "sa-paper",
                {"num_reads": 100},
                setting="quick",
                note="dwave-samplers SA, 100 reads (paper: 1000) to fit --quick",
            ),
            PlannerSpec.of(
                "ga-quick",
                "ga-paper",
                {"generations": 100},
                setting="quick",
                note="pygad, pop 512, 10 parents, mutation 0.2, 100 generations (paper: 1000)",
            ),
        ]
    else:
        specs += [
            PlannerSpec.of(
                "sa-paper",
                "sa-paper",
                setting="paper",
                note="dwave-samplers SA, 1000 reads as the paper",
            ),
            PlannerSpec.of(
                "ga-paper",
                "ga-paper",
                setting="paper",
                note="pygad, pop 512, 10 parents, mutation 0.2, 1000 generations as the paper; "
                "order crossover + inversion (pygad's own operators: ga-pygad)",
            ),
        ]
    specs += [
        PlannerSpec.of(
            "rl", "rl", setting="project", note="MaskablePPO policy, then 2-opt / or-opt"
        ),
        PlannerSpec.of(
            "rl-policy", "rl-policy", setting="project", note="the MaskablePPO policy alone"
        ),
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
            "fast-tsp",
            "fast-tsp",
            setting="reference",
            note="fast-tsp (local search on integer costs); a reference of the scale suite",
        ),
        PlannerSpec.of(
            "pyvrp",
            "pyvrp",
            setting="reference",
            note="PyVRP (hybrid genetic search): sorties as vehicles; the missions suite's "
            "reference",
        ),
        PlannerSpec.of(
            "serpentine-best",
            "serpentine",
            {"orientation": "best"},
            setting="reference",
            note="the boustrophedon that flies fastest under the field's motion model (rows or "
            "columns, either way in): the industry's pattern; the stop-and-turn baseline",
        ),
        PlannerSpec.of(
            "qubo-ls",
            "qubo",
            {"backend": "local", "polish": "local-search"},
            setting="project",
            note="the QUBO planner, then classical local search (labelled, not the paper's): "
            "2-opt/or-opt after the decomposition's open paths; for missions the sweep's QUBO "
            "loops in 65% of the budget, then planners.missions.sortie_search (moves within and "
            "between sorties under the tank and battery)",
        ),
        PlannerSpec.of(
            "ga-scale",
            "ga",
            dict(SCALE_PARAMS),
            setting="project",
            note="pygad with the project's long-tour operators (planners.ga.SCALE_PARAMS: "
            "edge-assembly crossover, population 32, 16 parents; the ga default since "
            "2026-12-24), not the paper's settings",
        ),
        PlannerSpec.of(
            "ga-pygad",
            "ga-paper",
            {"operators": "pygad"},
            setting="paper",
            note="plain pygad as the paper (its crossover/mutation + duplicate repair); "
            "about 9 s per generation on 6x6 here, so 1000 generations take hours",
        ),
    ]


def resolve_specs(
    tokens: Sequence[str] | None, *, quick: bool = False, amplify_token: bool | None = None
) -> list[PlannerSpec]:
    """Specs for ``--planners``: default labels (``sa-quick``) or registry names (``sa``).

    Raises:
        ValueError: an unknown planner name (the message lists the accepted ones).
    """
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


def with_time_limit(specs: Sequence[PlannerSpec], seconds: float | None) -> list[PlannerSpec]:
    """The specs with ``plan(time_limit_s=seconds)`` (``--time-limit``); None leaves them.

    The label stays (a figure's line is still "lkh"); the limit is in the row's config, so a
    rerun with another limit is another row, and the note says it. A ``paper`` setting becomes
    ``custom``: the paper's settings include its budgets (L = 100 ms, 1000 reads, 1000
    generations), which a common time limit replaces.
    """
    if seconds is None:
        return list(specs)
    return [
        dataclasses.replace(
            s,
            time_limit_s=float(seconds),
            setting="custom" if s.setting == "paper" else s.setting,
            note=f"{s.note}; time limit {seconds:g} s".lstrip("; "),
        )
        for s in specs
    ]


def estimate_seconds(spec: PlannerSpec, fld: Field) -> float:
    """A rough wall-time estimate of one run on this 2-core machine (for the start banner).

    Crude per-planner cost models calibrated on a few runs here; good to a factor of ~2.
    """
    n = fld.n_targets
    name, fixed = planners.resolve(spec.name)
    params = {**fixed, **dict(spec.params)}
    if spec.time_limit_s is not None and name in ("qubo", "sa", "ga", "rl", "pyvrp"):
        # plan(time_limit_s=...) is a wall-clock budget for the whole call
        return spec.time_limit_s + 0.1
    if name == "qubo":
        if n > 100:  # the decomposition's default budget
            return default_budget_s(n)
        limit = float(params.get("time_limit_s", 0.1))
        return limit + 0.1 + 2e-6 * n**3
    if name == "sa":
        # dwave SA: reads x sweeps x (n - 1)^2 spins; 100 reads on 6x6 took 3.6 s here
        reads = int(params.get("num_reads", 1000))
        return 0.05 + reads * (n - 1) ** 2 * 2.8e-5
    if name == "ga":
        # pygad's per-generation overhead dominates; 100 generations on 6x6 took 1.2 s here
        gens = int(params.get("generations", 1000))
        if params.get("operators") == "pygad":  # pygad's duplicate repair: ~9 s/gen on 6x6
            return 0.1 + gens * 1.5e-3 * n**2.4
        return 0.1 + gens * (6.5e-3 + 1.5e-4 * n)
    if name == "exact":
        return 0.005 * n + 1e-4 * n**2
    if name == "rl":
        return 0.05 + 0.002 * n
    if name in ("lkh", "fast-tsp"):
        limit = spec.time_limit_s or float(params.get("time_limit_s", 10.0))
        return min(limit, 0.005 + 1e-3 * n + 1e-6 * n**2)
    if spec.time_limit_s is not None:
        return min(spec.time_limit_s, 0.005 + 1e-3 * n)
    return 0.005 + 1e-3 * n
