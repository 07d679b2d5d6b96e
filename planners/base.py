"""The planner interface every solver implements, and the result every solver returns.

Modelled on dimod's one-sampler-interface: every planner is called the same way and reports its
timing under the same keys, so the benchmark treats them alike. Planners *never* score a tour:
the benchmark and the env re-score every tour with :func:`agri_gym.score_tour`.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from agri_gym.checks import describe
from agri_gym.field import Field

__all__ = [
    "DENSE_BUDGET_SHARE",
    "DENSE_S_PER_PAIR",
    "MAX_SETTING_INT",
    "POLISHES",
    "OutOfTime",
    "PlanResult",
    "Planner",
    "Stopwatch",
    "check_polish",
    "check_settings",
    "default_budget_s",
    "dense_estimate_s",
]

#: The accepted ``polish`` values: none, or a labelled classical variant (the local
#: search after the QUBOs; off by default so that the QUBO's own result stays visible).
POLISHES = (None, "2opt", "local-search")


def check_polish(polish: object) -> str | None:
    """``polish`` if it is one of :data:`POLISHES`, else a ``ValueError`` naming it."""
    if polish is not None and (not isinstance(polish, str) or polish not in POLISHES):
        raise ValueError(f"polish must be one of {POLISHES}, got {describe(polish)}")
    return polish


class OutOfTime(BaseException):
    """A planner's deadline passed inside a loop that cannot return early (caught by it).

    A ``BaseException``, so that a library's ``except Exception`` (pygad's) lets it through.
    """


#: The largest integer a planner setting may hold (anywhere inside it): planners hand their
#: integers to numpy, numba and the solvers' C code as 64-bit numbers.
MAX_SETTING_INT = 2**63 - 1
#: The deepest nesting of lists and dicts a setting may have (a deeper one breaks ``repr``).
MAX_SETTING_DEPTH = 32
#: How many values inside one setting :func:`check_settings` looks at (nested dicts, lists).
_MAX_WALK = 100_000


def check_settings(name: str, cls: type, params: Mapping[str, object]) -> None:
    """Refuse, before the planner is built, settings it cannot have.

    Args:
        name: the planner's registry name (for the message).
        cls: its class; its ``__init__`` signature lists the settings it takes.
        params: the settings given to :func:`planners.make`.

    Raises:
        TypeError: a setting the class does not take (the message lists the ones it does).
        ValueError: an integer beyond :data:`MAX_SETTING_INT` anywhere inside a setting (in a
            dict of sub-settings, a tuple of bounds), or lists and dicts nested over
            :data:`MAX_SETTING_DEPTH` deep; the planner's own checks do the rest.
    """
    taken = inspect.signature(cls).parameters.values()
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in taken):
        names = [p.name for p in taken if p.kind is not inspect.Parameter.VAR_POSITIONAL]
        unknown = [key for key in params if key not in names]
        if unknown:
            raise TypeError(
                f"planner {name!r} has no setting {describe(unknown[0])}; its settings: "
                f"{', '.join(names) or 'none'}"
            )
    for key, value in params.items():
        stack, seen = [(value, 0)], 0
        while stack and seen < _MAX_WALK:
            item, depth = stack.pop()
            seen += 1
            if isinstance(item, (dict, list, tuple)) and depth >= MAX_SETTING_DEPTH:
                raise ValueError(
                    f"planner {name!r}: setting {key!r} is nested over {MAX_SETTING_DEPTH} deep"
                )
            if isinstance(item, dict):
                stack.extend((v, depth + 1) for v in item.values())
            elif isinstance(item, (list, tuple)):
                stack.extend((v, depth + 1) for v in item)
            elif (
                isinstance(item, int) and not isinstance(item, bool) and abs(item) > MAX_SETTING_INT
            ):
                raise ValueError(
                    f"planner {name!r}: setting {key!r} holds {describe(item)}, beyond the "
                    "64-bit integers a planner takes"
                )


@dataclass(frozen=True)
class PlanResult:
    """What a planner returns.

    Attributes:
        tour: the planned visiting order of target cells (row-major indices), start first. An
            empty tour means the planner found no feasible tour (``info["feasible"]`` is False).
        wall_time_s: end-to-end time of ``plan()``, model building and decoding included.
        solver_time_s: time spent in the solver's core search only (the paper's "calculation
            time" for a cloud solver is its reported execution time).
        planner: the registry name of the planner that produced it.
        info: planner-specific details (``feasible``, ``repaired``, ``params``, ...). Every planner
            sets ``info["feasible"]``.
        tours: a fleet's plan, one tour per drone (:func:`agri_gym.score_fleet`); ``tour`` is
            then the first drone's. A one-drone result holds ``(tour,)`` (filled in: a result
            made with fewer than two tours always mirrors ``tour``).
        start_s: each drone's take-off time in seconds (the stagger), as long as ``tours``.
        launches_s: each drone's launch time of each sortie (``launches_s`` of
            :func:`agri_gym.score_fleet`: a refilled drone holds on the ground until then);
            empty when the plan has none.
    """

    tour: tuple[int, ...]
    wall_time_s: float
    solver_time_s: float
    planner: str
    info: Mapping[str, Any] = field(default_factory=dict)
    tours: tuple[tuple[int, ...], ...] = ()
    start_s: tuple[float, ...] = ()
    launches_s: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        if len(self.tours) < 2:  # one drone: the tours are the tour (also after a replace)
            object.__setattr__(self, "tours", (tuple(self.tour),) if self.tour else ())
            object.__setattr__(self, "start_s", (0.0,) if self.tour else ())
            object.__setattr__(self, "launches_s", ())
        elif len(self.start_s) != len(self.tours):
            raise ValueError(f"start_s has {len(self.start_s)} entries for {len(self.tours)} tours")
        elif self.launches_s and len(self.launches_s) != len(self.tours):
            raise ValueError(
                f"launches_s has {len(self.launches_s)} entries for {len(self.tours)} tours"
            )


@runtime_checkable
class Planner(Protocol):
    """Anything with a ``name`` and a ``plan`` method is a planner."""

    name: str

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Plan a tour of ``field``.

        Args:
            field: the field to cover.
            seed: the only source of randomness; the same seed gives the same tour (for
                planners whose search is bounded by work, not wall-clock time).
            time_limit_s: a wall-clock budget for the search, honoured to within 10%; ``None``
                uses the planner's own default.
        """
        ...


class Stopwatch:
    """Measures wall and solver time the same way for every planner.

    Usage::

        watch = Stopwatch()
        with watch.solver():
            ...  # the core search only
        PlanResult(tour, watch.wall_s, watch.solver_s, ...)
    """

    def __init__(self) -> None:
        self._start = time.perf_counter()
        self.solver_s = 0.0

    @property
    def started(self) -> float:
        """The ``time.perf_counter()`` reading when the stopwatch was made (for deadlines)."""
        return self._start

    def left_s(self, limit_s: float) -> float:
        """Seconds left of a ``limit_s`` budget that started with the stopwatch."""
        return limit_s - self.wall_s

    @contextmanager
    def solver(self) -> Iterator[None]:
        """Count the time spent inside the block as solver time."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.solver_s += time.perf_counter() - t0

    @property
    def wall_s(self) -> float:
        """Seconds since the stopwatch was made."""
        return time.perf_counter() - self._start


def default_budget_s(n_targets: int) -> float:
    """The budget of a ``plan()`` called without ``time_limit_s``: 5 ms a target, 2 .. 120 s.

    The default of the planners that search until a deadline (the decomposition, the sweep,
    the long-tour GA), so that one field gets the same default budget from each.
    """
    return float(min(120.0, max(2.0, 0.005 * n_targets)))


#: Seconds per target pair to build the dense matrix (measured on the loaded 2-core machine:
#: ~1.7e-7 without obstacles, ~7e-7 with them at 8,400-10,000 targets; rounded up).
DENSE_S_PER_PAIR = (2e-7, 8e-7)
#: Share of the budget the dense matrix may take before a planner that needs it falls back.
DENSE_BUDGET_SHARE = 0.6


def dense_estimate_s(field: Field) -> float:
    """Estimated seconds to build ``travel_time_matrix(field)``; 0 when it is cached.

    What every planner that needs the dense matrix checks against its time limit (95 s at
    15,434 targets, the largest public parcel: no 2 s budget holds it).
    """
    if "_dist" in field.__dict__ or field.n_targets < 1500:
        return 0.0
    pairs = field.n_targets * (field.n_targets - 1) / 2
    return pairs * DENSE_S_PER_PAIR[1 if field.has_obstacles else 0]
