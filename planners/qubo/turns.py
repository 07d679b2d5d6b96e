"""The paper's QUBO with the stop-and-turn terms, for a whole small field (``qubo`` direct).

Under ``DroneSpec(motion="stop-and-turn")`` the flight time of an order is the sum of the
local terms of :func:`agri_gym.costs.path_cost_terms`: ``pair_s`` over consecutive targets,
``turn_s`` over three consecutive ones (padded with ``-1``, "at rest", at both ends) and
``hop_s`` over four. The model here carries the first two, i.e. the paper's QUBO plus::

    sum_t sum_{i,j,k} turn_s(i, j, k) x[t, i] x[t+1, j] x[t+2, k]

and the boundary triples ``(-1, start, x1)`` (linear), ``(start, x1, x2)`` and
``(x_{m-1}, x_m, -1)`` (quadratic). ``hop_s`` (degree 4: a run that is one short leg, charged
``stop_s`` instead of its exact ``o(d)``; 0.17 s per 5 m hop at the defaults) is left out of
the model: the pair + turn sum is an upper bound under the trapezoid, and the planner picks
among the solver's feasible samples by the exact :func:`agri_gym.costs.tour_time_s`.

Which triples matter: ``turn_s`` is ``stop_s`` on almost every triple (any change of heading),
so it is written as ``stop_s + delta`` and the constant goes to the offset (a permutation has
exactly one triple per step). ``delta`` is non-zero only where ``i -> j -> k`` flies straight
on (``-stop_s``) or a leg is a detour (its end runs are charged exactly): a few percent of the
``m^3`` triples (numbers in ``docs/turns.md``), and only those become degree-3 terms.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from agri_gym.costs import PathCostTerms, path_cost_terms, tour_time_s
from agri_gym.field import Field
from planners.base import PlanResult, Stopwatch
from planners.decompose.swaths import plan_swaths
from planners.engine import warmup
from planners.qubo.direct import execution_time_s
from planners.qubo.formulation import resolve_penalty

if TYPE_CHECKING:
    import amplify

    from planners.qubo.planner import QuboPlanner

__all__ = ["OBJECTIVE_TURNS", "TurnQubo", "build_turn_qubo", "plan_turns"]


@dataclass(frozen=True, eq=False)
class TurnQubo:
    """The degree-3 model of one field and the map back to tours.

    Attributes:
        field: the field.
        terms: the motion terms the model is built from.
        model: the Amplify model (objective, one-hot constraints weighted ``lam``).
        variables: the ``(m, m)`` binaries; row ``r`` is step ``r + 1``, column ``c`` is
            ``field.targets[others[c]]``.
        others: target positions of the columns (the start left out).
        start: the start's position.
        pair: ``(n, n)`` ``pair_s`` minus ``shift_s`` off the diagonal.
        cube: ``(m, m, m)`` ``delta`` of the inner triples (``turn_s - stop_s``).
        shift_s: subtracted from every leg (the shortest ``pair_s``), as the paper's shift.
        lam: the one-hot weight.
        offset_s: a feasible tour's energy plus this is its pair + turn sum (seconds).
        hops: whether the degree-4 ``hop_s`` terms are in the model.
        n_cubic: non-zero degree-3 coefficients in the model (turn terms).
        n_quartic: non-zero degree-4 coefficients (hop terms, collinear windows only).
        n_cubic_dense: ``m^3 (m - 2)``, the count without the restriction.
        build_time_s: seconds to build.
    """

    field: Field
    terms: PathCostTerms
    model: amplify.Model
    variables: amplify.PolyArray
    others: np.ndarray
    start: int
    pair: np.ndarray
    cube: np.ndarray
    shift_s: float
    lam: float
    offset_s: float
    hops: bool
    n_cubic: int
    n_quartic: int
    n_cubic_dense: int
    build_time_s: float

    @property
    def size(self) -> int:
        """``m``: the targets other than the start."""
        return int(self.others.size)

    def energy(self, order: np.ndarray) -> float:
        """The model's objective for a feasible order of positions (start first), by hand.

        Recomputed from ``pair`` / ``cube`` / the boundary triples, not by Amplify: tests use
        it to check the model against :meth:`PathCostTerms.total_s`.
        """
        o = np.asarray(order, dtype=np.int64)
        col = {int(p): c for c, p in enumerate(self.others)}
        e = float(self.pair[o[:-1], o[1:]].sum())
        d = self._delta
        p = np.concatenate([[-1], o, [-1]])
        for a, b, c in zip(p[:-2], p[1:-1], p[2:], strict=True):
            if a >= 0 and c >= 0 and b != self.start and a != self.start:
                e += float(self.cube[col[int(a)], col[int(b)], col[int(c)]])
            else:
                e += float(d(int(a), int(b), int(c)))
        if self.hops and o.size > 1:
            e += float(self.terms.hop_s(p[:-3], p[1:-2], p[2:-1], p[3:]).sum())
        return e

    def _delta(self, a: int, b: int, c: int) -> float:
        value = self.terms.turn_s(np.array([a]), np.array([b]), np.array([c]))
        return float(value[0]) - self.terms.stop_s

    def decode(self, x: np.ndarray) -> np.ndarray | None:
        """Positions (start first) of a feasible ``(m, m)`` assignment, else ``None``."""
        x = np.asarray(x)
        if self.size and not (np.all(x.sum(0) == 1) and np.all(x.sum(1) == 1)):
            return None
        return np.concatenate([[self.start], self.others[np.argmax(x, axis=1)]]).astype(np.int64)


def _hop_terms(terms: PathCostTerms, q: Any, start: int, others: np.ndarray) -> tuple[Any, int]:
    """``sum_k hop_s(p_k .. p_k+3)`` as a polynomial, anchored so that it stays sparse.

    Slots of the padded order: ``-1, start, X_1 .. X_m, -1``. A window whose end slot ``h``
    is a variable is split with the anchor ``-1`` (valid on one-hot rows, ``sum_h x = 1``):
    ``f(h, i, j, k) = f(-1, i, j, -1) + [f(h, i, j, -1) - f(-1, i, j, -1)] + [f(-1, i, j, k)
    - f(-1, i, j, -1)] + [the rest]``; the first is a pair term (short straight legs), the
    next two are non-zero only where a short leg is continued straight on, and the rest only
    where it is continued at both ends (degree 4 on collinear windows).
    """
    from amplify import einsum

    m = others.size
    slots: list[int | None] = [-1, start, *([None] * m), -1]  # None: variable (row = slot - 2)
    out: Any = 0.0
    n4 = 0
    letters = "abcd"

    def add(window: list[int], tensor: np.ndarray) -> Any:
        var = [s for s in window if slots[s] is None]
        t = tensor.reshape([m] * len(var)) if var else tensor.reshape(())
        if not var:
            return float(t)
        t = np.where(_distinct(len(var), m), t, 0.0)  # a permutation repeats no cell
        if not np.any(t):
            return 0.0
        sub = "".join(letters[: len(var)])
        spec = sub + "," + ",".join(sub) + "->"
        return einsum(spec, np.ascontiguousarray(t), *(q[s - 2] for s in var))

    def grid(window: list[int], fixed: dict[int, int]) -> list[np.ndarray]:
        cands = [
            np.array([fixed[s]])
            if s in fixed
            else (others if slots[s] is None else np.array([slots[s]]))
            for s in window
        ]
        return [g.ravel() for g in np.meshgrid(*cands, indexing="ij")]

    # the windows' tensors depend only on which slots are variable, fixed or anchored: every
    # interior window has the same ones, so each pattern is evaluated once (m^4 entries)
    tensors: dict[tuple[int | None, ...], np.ndarray] = {}

    for k0 in range(m):  # windows k0 .. k0 + 3 of the m + 3 slots
        w = [k0, k0 + 1, k0 + 2, k0 + 3]
        ends = [s for s in (w[0], w[3]) if slots[s] is None]

        def f(anchored: list[int], w: list[int] = w) -> tuple[list[int], np.ndarray]:
            """The window with ``anchored`` slots set to -1 (and dropped from the window)."""
            keep = [s for s in w if s not in anchored]
            pattern = tuple(-1 if s in anchored else slots[s] for s in w)
            if pattern not in tensors:
                h, i, j, k = grid(w, dict.fromkeys(anchored, -1))
                value = np.asarray(terms.hop_s(h, i, j, k), dtype=np.float64)
                tensors[pattern] = value.reshape([m for s in keep if slots[s] is None] or [1])
            return keep, tensors[pattern]

        keep0, base = f(ends)
        out = out + add(keep0, base)
        if not ends:
            continue
        parts = []
        for e in ends:
            keep_e, part = f([s for s in ends if s != e])
            axis = [s for s in keep_e if slots[s] is None].index(e)
            diff = part - np.expand_dims(base, axis)
            out = out + add(keep_e, diff)
            parts.append(diff)
        if len(ends) == 2:
            keep_f, full = f([])
            rest = full - parts[0][..., None] - parts[1][None, ...] - base[None, ..., None]
            rest[np.abs(rest) <= 1e-12] = 0.0
            n4 += int(np.count_nonzero(np.where(_distinct(rest.ndim, m), rest, 0.0)))
            out = out + add(keep_f, rest)
    return out, n4


def _distinct(d: int, m: int) -> np.ndarray:
    """``(m,) * d`` mask: True where the ``d`` indices are pairwise different."""
    idx = np.meshgrid(*([np.arange(m)] * d), indexing="ij")
    ok = np.ones([m] * d, dtype=bool)
    for a in range(d):
        for b in range(a + 1, d):
            ok &= idx[a] != idx[b]
    return ok


def build_turn_qubo(field: Field, lam: float | None = None, hops: bool = True) -> TurnQubo:
    """Build the pair + turn model of ``field`` (any motion model; paper: no turn terms).

    ``lam`` defaults to the paper-QUBO rule on the shifted pair costs (``planners.qubo``'s
    ``"shifted"``) with every leg also charged one stop (``pair_s + stop_s``): a repaired
    tour adds at most one leg, and its stop, per emptied slot.
    """
    # amplify is the optional qubo extra
    from amplify import Model, VariableGenerator, einsum, one_hot

    t0 = time.perf_counter()
    terms = path_cost_terms(field)
    n = field.n_targets
    start = int(field.target_position[field.start])
    others = np.array([k for k in range(n) if k != start], dtype=np.int64)
    m = others.size
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    raw = np.asarray(terms.pair_s(ii.ravel(), jj.ravel()), dtype=np.float64).reshape(n, n)
    np.fill_diagonal(raw, 0.0)
    stop = terms.stop_s
    charged = raw + stop
    np.fill_diagonal(charged, 0.0)
    pen = resolve_penalty("shifted", charged, start)
    shift = float(raw[~np.eye(n, dtype=bool)].min()) if n >= 2 else 0.0
    pair = raw - shift
    np.fill_diagonal(pair, 0.0)
    lam_v = float(pen.lam) if lam is None else float(lam)

    def delta(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
        return np.asarray(terms.turn_s(a, b, c), dtype=np.float64) - stop

    cube = np.zeros((m, m, m))
    if m >= 3:
        a, b, c = np.meshgrid(others, others, others, indexing="ij")
        cube = delta(a.ravel(), b.ravel(), c.ravel()).reshape(m, m, m)
        # a triple with a repeated cell is never flown by a permutation
        idx = np.arange(m)
        cube[idx, idx, :] = 0.0
        cube[:, idx, idx] = 0.0
        cube[idx, :, idx] = 0.0
    gen = VariableGenerator()
    q = gen.array("Binary", shape=(m, m))
    objective: Any = 0.0
    n_cubic = 0
    if m:
        first = pair[start, others] + delta(np.full(m, -1), np.full(m, start), others)
        objective = (q[0] * first).sum()
        if m == 1:
            objective = objective + (q[0] * delta(np.full(1, start), others, np.full(1, -1))).sum()
        else:
            inner = np.ascontiguousarray(pair[np.ix_(others, others)])
            objective = objective + einsum("ij,ti,tj->", inner, q[:-1], q[1:])
            oi, oj = np.repeat(others, m), np.tile(others, m)
            head = delta(np.full(m * m, start), oi, oj).reshape(m, m)
            tail = delta(oi, oj, np.full(m * m, -1)).reshape(m, m)
            np.fill_diagonal(head, 0.0)
            np.fill_diagonal(tail, 0.0)
            objective = objective + einsum("ij,i,j->", head, q[0], q[1])
            objective = objective + einsum("ij,i,j->", tail, q[m - 2], q[m - 1])
        if m >= 3:
            n_cubic = int(np.count_nonzero(cube)) * (m - 2)
            # Amplify keeps only the non-zero products of the cube
            objective = objective + einsum("ijl,ti,tj,tl->", cube, q[:-2], q[1:-1], q[2:])
    n_quartic = 0
    if hops and m >= 1:
        hop_poly, n_quartic = _hop_terms(terms, q, start, others)
        objective = objective + hop_poly
    # a permutation has m + 1 padded triples (each paid stop_s + delta) and m legs
    offset = (m + 1) * stop + m * shift
    model = Model(objective, lam_v * (one_hot(q, axis=1) + one_hot(q, axis=0)))
    return TurnQubo(
        field=field,
        terms=terms,
        model=model,
        variables=q,
        others=others,
        start=start,
        pair=pair,
        cube=cube,
        shift_s=shift,
        lam=lam_v,
        offset_s=float(offset),
        hops=hops,
        n_cubic=n_cubic,
        n_quartic=n_quartic,
        n_cubic_dense=int(m**3 * max(m - 2, 0)),
        build_time_s=time.perf_counter() - t0,
    )


#: Seconds per ``m^5`` (``m`` = targets besides the start) to build the turn model with its hop
#: terms: measured 0.3-1.0 us on the loaded 2-core machine at m = 11..15 (rounded up).
TURN_BUILD_S_PER_M5 = 1.5e-6
#: The share of the budget the turn model's build may take; past it the swath QUBO plans alone.
TURN_BUILD_SHARE = 0.5


def turn_build_estimate_s(n_targets: int) -> float:
    """Estimated seconds to build the turn model of a field of ``n_targets`` targets."""
    return TURN_BUILD_S_PER_M5 * max(n_targets - 1, 0) ** 5


#: Under stop-and-turn on small fields, the share of the budget the swath QUBO gets beside the
#: turn model (a direct QUBO of at most ``(2 S) ** 2`` variables; its rounds take ~0.01 s).
SWATH_SHARE = 0.2
#: Replicas of the local engine on the turn model: 8 miss optima that 32 find in 2 s (measured
#: on small obstacle fields).
TURN_REPLICAS = 32
#: Amplify's quadratisation of the degree-3/4 terms for a quadratic client (docs/turns.md).
QUADRATIZATION: Literal["IshikawaKZFD", "Substitute"] = "IshikawaKZFD"
OBJECTIVE_TURNS = (
    "flight time under stop-and-turn (pair + turn + hop terms; samples ranked exactly)"
)


def plan_turns(
    planner: QuboPlanner,
    field: Field,
    seed: int | None,
    limit: float,
    budgeted: bool,
    backend: str,
    watch: Stopwatch,
) -> PlanResult:
    """The degree-3 stop-and-turn model through ``amplify.solve`` (any Amplify client).

    A quadratic client (the local engine) gets Amplify's ``IshikawaKZFD`` quadratisation
    (one auxiliary binary per degree-3/4 term; exact as a minimum over the auxiliary, so no
    penalty weight). Amplify's default, ``Substitute`` (an auxiliary per product of two
    variables, held by a penalty), found the optimum far less often here (docs/turns.md).
    The swath QUBO runs beside it in a share of the budget (:func:`_swath_candidate`); the
    faster tour is kept.
    """
    # amplify is the optional qubo extra
    import amplify

    warm_s = 0.0
    if backend == "local":
        # a no-op after the planner's construction (which loads the kernels); only if the
        # backend resolved otherwise then does it load here, inside the budget
        warm_s = warmup("all")
    tq = build_turn_qubo(field)
    # Amplify's conversion and quadratisation, and the decoding, around the search
    reserve = 0.05 + 4e-6 * (tq.n_cubic + tq.size**3)
    spent = watch.wall_s
    swath_s = SWATH_SHARE * limit
    solver_limit = limit if not budgeted else max(0.1 * limit, limit - spent - reserve - swath_s)
    replicas = TURN_REPLICAS if backend == "local" and planner.num_replicas is None else None
    client = planner.client(backend, solver_limit, seed, num_replicas=replicas)
    t0 = time.perf_counter()
    result = amplify.solve(
        tq.model, client, filter_solution=False, quadratization_method=QUADRATIZATION
    )
    call_s = time.perf_counter() - t0
    best: tuple[float, float, np.ndarray] | None = None
    for sol in result.solutions:
        x = np.rint(np.asarray(tq.variables.evaluate(sol.values), dtype=np.float64))
        order = tq.decode(x)
        if order is None:
            continue
        exact = tour_time_s(field, field.targets[order])
        if best is None or exact < best[0]:
            best = (exact, float(sol.objective), order)
    info: dict[str, Any] = {
        "objective": OBJECTIVE_TURNS,
        "method": "direct-turns",
        "num_variables": tq.size**2,
        "num_cubic_terms": tq.n_cubic,
        "num_cubic_terms_dense": tq.n_cubic_dense,
        "quadratized_variables": len(result.intermediate.model.objective.variables),
        "quadratization": QUADRATIZATION if backend == "local" else "none (degree 4 native)",
        "num_quartic_terms": tq.n_quartic,
        "build_time_s": tq.build_time_s,
        "warmup_s": warm_s,
        "solve_call_s": call_s,
        "num_solutions": len(result.solutions),
        "params": {
            "backend": backend,
            "lambda": tq.lam,
            "time_limit_s": limit,
            "solver_time_limit_s": solver_limit,
            "seed": seed,
        },
        "repaired": False,
    }
    solver_s = execution_time_s(result, call_s)
    swath = _swath_candidate(planner, field, seed, backend, limit, watch)
    info["swath_candidate"] = {k: v for k, v in swath.items() if k != "tour"}
    if best is None and swath["tour"] is None:
        info["feasible"] = False
        return PlanResult((), watch.wall_s, call_s, planner.name, info)
    if best is None or (swath["tour"] is not None and swath["flight_time_s"] < best[0]):
        info.update(feasible=True, method="direct-turns+swaths", chosen="swaths")
        return PlanResult(swath["tour"], watch.wall_s, solver_s, planner.name, info)
    info.update(feasible=True, energy=best[1], energy_offset_s=tq.offset_s, chosen="turns")
    tour = tuple(int(c) for c in field.targets[best[2]])
    return PlanResult(tour, watch.wall_s, solver_s, planner.name, info)


def _swath_candidate(
    planner: QuboPlanner,
    field: Field,
    seed: int | None,
    backend: str,
    limit: float,
    watch: Stopwatch,
) -> dict[str, Any]:
    """The swath QUBO on a small field, beside the turn model, in what is left of it.

    The turn model covers every order but its quadratisation hides long serpentines
    (2x6 and 6x2 strips, docs/turns.md); the swath QUBO holds exactly those tours.
    """
    left = 0.97 * limit - watch.wall_s
    if left < 0.01:
        return {"tour": None, "skipped": "no time left"}
    tour, sinfo = plan_swaths(
        field, planner.decompose_solver(backend), time_limit_s=left, seed=seed or 0, mixed=True
    )
    return {
        "tour": tour,
        "flight_time_s": tour_time_s(field, tour),
        "time_limit_s": left,
        "swaths": sinfo["swaths"],
        "orientation": sinfo["orientation"],
    }
