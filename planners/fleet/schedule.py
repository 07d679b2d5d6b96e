"""Take-off staggers that make a fleet plan conflict-free, proven by the scorer.

The tours are fixed; what is left to choose is when each drone takes off. Drone 1 leaves at 0;
each next drone takes the earliest of a growing ladder of take-off times after the previous
one (``gap`` = the time to fly one separation, times 1, 2, 3, 4, 6, 8, ...) for which
:func:`agri_gym.score_fleet` finds no conflict among the drones scheduled so far (the station's
queue, waits included, is the scorer's); when the time left cannot hold the whole ladder, a
few rungs spread over it (:data:`SPARSE_RUNGS`) are tried, then the rungs between the last
conflicting one and the first conflict-free one are bisected for an earlier one. If none of
the ladder works, seeded random take-offs within one first sortie (or the ladder's span) of
the previous drone's are tried until :data:`RANDOM_TRIES`; if none works either, the drone
takes off once every earlier drone has landed for good, which no conflict can follow: the
plan is conflict-free by construction, and the final :func:`~agri_gym.score_fleet` says so.

The deadline is the whole stagger's: a scoring's cost grows with the drones' flight time
(the scorer samples every pair of drones along it), so each trial is estimated first
(:class:`ScoringClock`, from the scorings already timed) and not started when it would end
past the deadline; the drones left then take off one after another (recorded in
:attr:`Stagger.fallback`). A last drone that takes off after the others have landed needs no
separation check, so the final score of such a plan is the scorer's without one (its makespan
and validity are the same, and it costs one scoring of each tour alone).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np

from agri_gym.field import Field
from agri_gym.fleet import FleetScore, FleetSpec, score_fleet
from planners.fleet.quick_split import load_factor

__all__ = ["LADDER", "ScoringClock", "Stagger", "stagger", "stagger_plan"]

#: Multiples of the separation gap tried as a drone's take-off after the previous drone's. The
#: rungs past 256 (6-24 min at 7 m/s and 10 m) are for drones whose paths cross late: on the
#: 50 ha field of scripts/bench_fleet.py two consecutive pieces of one giant tour conflicted at
#: every rung up to 256 and were flown one after the other (16,285 s), while 384 gap lengths
#: apart they fly together (8,662 s).
LADDER = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024)
#: The least gap (seconds) between two take-offs.
MIN_GAP_S = 0.5
#: The rungs tried first when the time left cannot hold the whole ladder (then bisected).
SPARSE_RUNGS = (0, 3, 7, 11, 15, 17, 19)
#: Random take-offs tried once the ladder fails.
RANDOM_TRIES = 48
#: Seconds per drone and sampled instant of the separation check before one was timed
#: (measured ~0.8-1.8 us on the loaded 2-core machine; rounded up).
SAMPLE_S = 2.5e-6
#: Safety factor on an estimated scoring.
ESTIMATE_MARGIN = 1.25


class ScoringClock:
    """Estimates what one :func:`agri_gym.score_fleet` with the separation check costs.

    The check samples each drone every ``step`` seconds of the makespan; the cost per drone
    and instant starts at :data:`SAMPLE_S` and is updated from every scoring timed here.

    Args:
        field: the field.
        fleet: the fleet's rules (its separation and sampling step).
    """

    def __init__(self, field: Field, fleet: FleetSpec) -> None:
        speed = field.drone.speed_mps
        sep = max(fleet.separation_m, 1e-9)
        self.step_s = fleet.step_s or min(0.1, sep / (16.0 * speed))
        self.per_sample_s = SAMPLE_S * load_factor()
        self.fixed_s = 0.0

    def estimate_s(self, n_drones: int, makespan_s: float) -> float:
        """Seconds one scoring of ``n_drones`` over ``makespan_s`` is expected to take."""
        samples = n_drones * (makespan_s / self.step_s + 2.0)
        return ESTIMATE_MARGIN * (self.fixed_s + samples * self.per_sample_s)

    def score(
        self, field: Field, tours: Sequence[tuple[int, ...]], fleet: FleetSpec, starts: list[float]
    ) -> FleetScore:
        """:func:`agri_gym.score_fleet` of ``tours`` at ``starts``, timed (to learn the rate)."""
        spec = dataclasses.replace(fleet, n_drones=len(tours))
        t0 = time.perf_counter()
        out = score_fleet(field, list(tours), fleet=spec, start_s=starts)
        spent = time.perf_counter() - t0
        samples = len(tours) * (out.makespan_s / self.step_s + 2.0)
        if np.isfinite(samples) and samples > 0:
            self.per_sample_s = max(SAMPLE_S / 4, spent / samples)
        return out


@dataclasses.dataclass(frozen=True)
class Stagger:
    """A stagger's result.

    Attributes:
        start_s: each drone's take-off time.
        score: the plan's :class:`agri_gym.FleetScore`.
        fallback: why some drones take off one after another ("" when none does).
    """

    start_s: tuple[float, ...]
    score: FleetScore
    fallback: str


def _alone(
    field: Field, tours: Sequence[tuple[int, ...]], fleet: FleetSpec, starts: list[float]
) -> FleetScore:
    """The score without the separation check (the drones' schedule, waits and makespan)."""
    spec = dataclasses.replace(fleet, n_drones=len(tours), separation_m=0.0)
    return score_fleet(field, list(tours), fleet=spec, start_s=starts)


def stagger_plan(
    field: Field,
    tours: Sequence[tuple[int, ...]],
    fleet: FleetSpec,
    *,
    deadline: float,
    seed: int = 0,
) -> Stagger:
    """Each drone's take-off time (module docstring), the plan's score and any fallback.

    Args:
        field: the field.
        tours: one tour per drone (drone order is take-off order).
        fleet: the rules (separation, station slots); its ``n_drones`` is ``len(tours)``.
        deadline: a ``time.perf_counter()`` reading; no scoring is started that is expected
            to end after it (the drones left then take off one after another).
        seed: the random take-offs' seed.
    """
    rng = np.random.default_rng(seed)
    k = len(tours)
    if fleet.separation_m <= 0 or k == 1:
        starts = [0.0] * k
        return Stagger(tuple(starts), _alone(field, tours, fleet, starts), "")
    clock = ScoringClock(field, fleet)
    gap = max(MIN_GAP_S, fleet.separation_m / field.drone.speed_mps)
    alone = [_alone(field, [t], fleet, [0.0]).makespan_s for t in tours]
    starts = [0.0]
    last: FleetScore | None = None  # the real score of the last conflict-free prefix
    late: list[int] = []
    for r in range(1, k):
        chosen = None
        prefix = tours[: r + 1]

        def affordable(trial: list[float], n: int = r + 1, keep: int = 0) -> bool:
            """One more scoring fits, and ``keep`` more scorings of each later drone after it."""
            span = max(s + a for s, a in zip(trial, alone[:n], strict=True))
            cost = clock.estimate_s(n, span)
            later = keep * (k - n) * clock.estimate_s(k, span + max(alone))
            return time.perf_counter() + cost + later <= deadline

        def trial_at(rung: int) -> list[float]:
            return [*starts, starts[-1] + LADDER[rung] * gap]

        worst = trial_at(len(LADDER) - 1)
        left = deadline - time.perf_counter()
        need = len(LADDER) + (k - 1 - r) * len(SPARSE_RUNGS)  # this drone's, the later ones'
        if left >= need * clock.estimate_s(k, max(worst[-1], 0) + max(alone)):
            rungs = list(range(len(LADDER)))  # time for the whole ladder, in order
        else:  # short of time: every few rungs, then back down between a miss and a hit
            rungs = list(SPARSE_RUNGS)
        missed, hit = -1, -1
        for rung in rungs:
            trial = trial_at(rung)
            if not affordable(trial):
                break
            score = clock.score(field, prefix, fleet, trial)
            if not score.conflicts:
                chosen, last, hit = trial[-1], score, rung
                break
            missed = rung
        if chosen is not None and rungs == list(SPARSE_RUNGS):
            while hit - missed > 1:  # bisect for an earlier conflict-free rung
                mid = (missed + hit) // 2
                trial = trial_at(mid)
                if not affordable(trial, keep=len(SPARSE_RUNGS)):  # the later drones first
                    break
                score = clock.score(field, prefix, fleet, trial)
                if score.conflicts:
                    missed = mid
                else:
                    hit, chosen, last = mid, trial[-1], score
        span = max(LADDER[-1] * gap, _first_sortie_s(field, tours[r]))
        for _ in range(RANDOM_TRIES if chosen is None else 0):
            trial = [*starts, starts[-1] + gap + float(rng.uniform(0.0, span))]
            if not affordable(trial):
                break
            score = clock.score(field, prefix, fleet, trial)
            if not score.conflicts:
                chosen, last = trial[-1], score
                break
        if chosen is None:  # after every earlier drone is done: nothing left in the air
            done = _alone(field, tours[:r], fleet, starts).makespan_s
            chosen = max(done, starts[-1]) + gap
            late.append(r)
            last = None
        starts.append(chosen)
    fallback = ""
    if late:
        fallback = (
            f"drone(s) {', '.join(str(r + 1) for r in late)} take off after the earlier ones "
            "land (no conflict-free stagger found within the deadline)"
        )
    if last is not None:  # the last drone's accepted trial scored the whole plan
        return Stagger(tuple(starts), last, fallback)
    # the last drone flies alone: the earlier ones were checked, no separation check is left
    return Stagger(tuple(starts), _alone(field, tours, fleet, starts), fallback)


def stagger(
    field: Field,
    tours: Sequence[tuple[int, ...]],
    fleet: FleetSpec,
    *,
    deadline: float,
    seed: int = 0,
) -> tuple[tuple[float, ...], FleetScore]:
    """Each drone's take-off time and the plan's :class:`FleetScore` (:func:`stagger_plan`).

    Args:
        field: the field.
        tours: one tour per drone (drone order is take-off order).
        fleet: the rules (separation, station slots); its ``n_drones`` is ``len(tours)``.
        deadline: a ``time.perf_counter()`` reading after which every later drone waits for
            the earlier ones to land.
        seed: the random take-offs' seed.
    """
    out = stagger_plan(field, tours, fleet, deadline=deadline, seed=seed)
    return out.start_s, out.score


def _first_sortie_s(field: Field, tour: tuple[int, ...]) -> float:
    """Flight time of the tour's first sortie (its whole path when it has no return)."""
    spec = FleetSpec(n_drones=1, separation_m=0.0)
    score = score_fleet(field, [tour], fleet=spec)
    return score.landings_s[0][0] if score.landings_s and score.landings_s[0] else 0.0
