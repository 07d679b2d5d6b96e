"""The paper's QUBO, built with the Amplify SDK, and the planner that solves it.

Formulation
-----------
Binary ``x[t, i]`` is 1 when the UAV is at target ``i`` at step ``t``; ``n`` targets, ``n`` steps
``t = 0 .. n-1``, an open path. Paper eq. (3)::

    H = A * H_dist + lambda * (H_time + H_visit)
    H_dist  = sum_{t=0}^{n-2} sum_{i,j} T[i, j] x[t, i] x[t+1, j]
    H_time  = sum_{t=0}^{n-1} (1 - sum_i x[t, i]) ** 2      (one cell per step)
    H_visit = sum_{i=0}^{n-1} (1 - sum_t x[t, i]) ** 2      (every cell once)

``T`` is :func:`agri_gym.travel_time_matrix` (obstacle-aware, so no-fly and free cells are handled
by the times themselves; only targets are variables). The start is fixed, ``x[0, start] = 1``,
which zeroes the rest of row 0 and of the start's column: ``m = n - 1`` steps by ``m`` targets,
``m ** 2`` variables, and the first leg becomes the linear term ``T[start, i] x[1, i]``. The one-hot
constraints on both axes are Amplify ``one_hot`` constraints (weight ``lambda``), so a solver that
supports them natively (Amplify AE, our local engine) gets them as constraints and any other
solver gets Amplify's own penalty ``lambda * (sum - 1) ** 2``.

The paper's off-by-one
----------------------
The paper's C2 and ``H_visit`` sum over ``t = 0 .. n-2`` (``n - 1`` steps) while asking every one
of the ``n`` cells to be visited once, and its ``H_time`` covers only those ``n - 1`` steps. ``n``
cells cannot each take one of ``n - 1`` slots with one cell per slot (pigeonhole), so the paper's
constraints have no feasible point and its Hamiltonian has no zero-penalty state. Here every sum
runs over all ``n`` steps ``t = 0 .. n-1`` (an open path of ``n`` cells has ``n - 1`` legs, which is
where the ``n - 2`` belongs: only in ``H_dist``).

Penalty
-------
``penalty="paper"``: A = lambda = 1 on the raw ``T``, for reproduction. It is not sound: an open
serpentine with one interior step left empty drops two 1 s legs and pays 2 in penalty, so its
energy equals the optimum ``n - 1`` and the minimum is reached by infeasible states (tests show it
with CP-SAT on the QUBO).

``penalty="shifted"`` (the default) subtracts ``c``, the shortest leg, from every leg:
``T' = T - c`` off the diagonal (the diagonal, used only by infeasible "stay" states, stays 0).
Every feasible tour has ``m`` legs, so its energy is ``A * (L - m c)``: the order of feasible
tours is unchanged, and ``T' >= 0``. Write ``P(x) = H_time + H_visit`` and
``D(x) = H_dist`` on ``T'``. Two facts, for any ``x``:

1. ``E(x) >= lambda * P(x)`` because ``D >= 0``; an infeasible ``x`` has ``P >= 1``, so
   ``lambda > A * (L* - m c)`` makes it worse than the best tour ``L*``. On a full rectangle
   from a corner ``L* = m c`` (a serpentine of side steps), so there *any* ``lambda > 0`` works:
   this is the Amplify TSP tutorial's shift.
2. Repair: take a maximum matching ``k`` of the ones (rows to columns). Keeping one entry per row
   and per column removes at most ``E_r + E_c`` ones (the excess over 1 in rows and columns), so
   with ``Z_r, Z_c`` the empty rows and columns ``m - k <= Z_r + E_c`` and ``m - k <= Z_c + E_r``,
   hence ``2 (m - k) <= P(x)`` (``(1 - s) ** 2 >= |1 - s|`` for integer ``s``). Flying the matched
   cells in step order, joining each gap (at most ``m - k``) with one leg and appending the
   ``m - k`` missing cells gives a feasible tour ``y`` with
   ``D(y) <= D(x) + 2 (m - k) T'_max <= D(x) + P(x) T'_max`` (dropping ones only removes
   non-negative terms). So ``lambda > A * T'_max`` makes ``E(x) > A * D(y) >= E*``.

Hence with ``bound = min(T'_max, L_ub - m c)``, where ``L_ub`` is any feasible tour's length
(a nearest-neighbour tour here, an upper bound on ``L*``), every ground state is a feasible tour
of minimum flight time as soon as ``lambda > A * bound``. The default takes ``A = 1`` and
``lambda = max(c, 1.01 * bound)``: on rectangles ``bound = 0`` and ``lambda`` is one side step
(1 s), the scale at which the issue measured dwave Tabu solving 6x6; on obstacle fields it is just
above the proven bound, no larger, because a larger penalty makes the landscape harder to anneal.

``penalty=<number>`` uses the shifted ``T'`` with that ``lambda``; ``penalty="max-t"`` the raw ``T``
with ``lambda = max T`` (Lucas' rule of thumb). ``info["params"]["penalty"]`` records the
resolved weights and whether the ground state is guaranteed feasible.

Size limit
----------
``m ** 2`` variables and about ``m ** 3`` couplings (every pair of cells at adjacent steps, plus
the one-hot pairs): 10x10 has 9,801 variables and 1.9 M terms (about 0.4 s to build, 0.9 s and
~0.7 GB to export as a dict); 12x12 has 20,449 variables and 5.8 M terms (1.2 s, 6 s, ~2.2 GB).
Fields with more than :data:`MAX_TARGETS` targets are refused with a ``ValueError``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import timedelta
from itertools import chain
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from agri_gym import Field, travel_time_matrix
from planners.base import PlanResult, Stopwatch, check_seed, check_time_limit

if TYPE_CHECKING:
    import amplify
    import dimod

__all__ = [
    "BACKENDS",
    "DEFAULT_TIME_LIMIT_S",
    "DIRECT_MAX_TARGETS",
    "MAX_TARGETS",
    "PENALTIES",
    "AmplifyCloudError",
    "Penalty",
    "PenaltyQubo",
    "QuboFormulation",
    "QuboPlanner",
    "assignment_from_tour",
    "build_formulation",
    "decode_assignment",
    "greedy_repair",
    "resolve_penalty",
    "select_tour",
]

#: The paper's Amplify AE time limit L.
DEFAULT_TIME_LIMIT_S = 0.1
#: Largest number of targets the formulation accepts (12x12: 20,449 variables, 5.8 M terms).
MAX_TARGETS = 144
#: Above this many targets ``QuboPlanner`` plans by the decomposition (10x10 stays direct).
DIRECT_MAX_TARGETS = 100
#: Under stop-and-turn, fields up to this many targets get the degree-3 turn model
#: (:mod:`planners.decompose.turns`; 16 targets: 43,875 dense triples, 910 non-zero on a 4x4).
TURN_DIRECT_MAX_TARGETS = 16
TURN_REPLICAS = 32
QUADRATIZATION: Literal["IshikawaKZFD", "Substitute"] = "IshikawaKZFD"
OBJECTIVE_TURNS = (
    "flight time under stop-and-turn (pair + turn + hop terms; samples ranked exactly)"
)
OBJECTIVE_DISTANCE = "distance/speed proxy (travel_time_matrix)"
BACKENDS = ("auto", "local", "amplify-ae")
PENALTIES = ("shifted", "paper", "max-t")


class AmplifyCloudError(RuntimeError):
    """The Amplify cloud (AE) could not be reached or refused the request."""


def _check_positive_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


# ----------------------------------------------------------------------------- penalty
@dataclass(frozen=True)
class Penalty:
    """Resolved weights of ``A * H_dist + lambda * (H_time + H_visit)``.

    Attributes:
        name: ``"shifted"``, ``"paper"``, ``"max-t"`` or ``"custom"``.
        a: weight ``A`` of the distance term.
        lam: weight ``lambda`` of both one-hot penalties.
        shift_s: seconds subtracted from every leg (``c``; 0 for the raw ``T``).
        bound_s: ``lambda > a * bound_s`` proves every ground state a feasible optimal tour
            (see the module docstring).
        guaranteed: whether ``lam > a * bound_s``.
    """

    name: str
    a: float
    lam: float
    shift_s: float
    bound_s: float
    guaranteed: bool

    def as_dict(self) -> dict[str, Any]:
        """JSON-serialisable form, for ``info["params"]``."""
        return {
            "name": self.name,
            "A": self.a,
            "lambda": self.lam,
            "shift_s": self.shift_s,
            "bound_s": self.bound_s,
            "ground_state_feasible": self.guaranteed,
        }


def _nearest_neighbour_length(times: np.ndarray, start: int) -> float:
    n = times.shape[0]
    unvisited = np.ones(n, dtype=bool)
    unvisited[start] = False
    here, total = start, 0.0
    for _ in range(n - 1):
        row = np.where(unvisited, times[here], np.inf)
        nxt = int(np.argmin(row))
        total += float(row[nxt])
        unvisited[nxt] = False
        here = nxt
    return total


def resolve_penalty(penalty: object, times: np.ndarray, start: int) -> Penalty:
    """Turn a ``penalty`` argument into weights for a travel-time matrix.

    Args:
        penalty: ``"shifted"`` (default rule), ``"paper"``, ``"max-t"`` or a positive number
            (``lambda`` on the shifted times).
        times: ``(n, n)`` travel times indexed like ``field.targets``.
        start: index of the start in ``times``.

    Raises:
        ValueError: unknown name, or a number that is not positive and finite.
    """
    n = times.shape[0]
    m = n - 1
    legs = np.zeros(1) if n < 2 else times[~np.eye(n, dtype=bool)]
    c = float(legs.min())
    t_max = float(legs.max())
    length_ub = _nearest_neighbour_length(times, start) if n >= 2 else 0.0

    def bound(shift: float) -> float:
        return max(0.0, min(t_max - shift, length_ub - m * shift))

    if isinstance(penalty, str):
        if penalty == "shifted":
            b = bound(c)
            lam = max(c, 1.01 * b)
            return Penalty("shifted", 1.0, lam, c, b, lam > b)
        if penalty == "paper":
            b = bound(0.0)
            return Penalty("paper", 1.0, 1.0, 0.0, b, b < 1.0)
        if penalty == "max-t":
            b = bound(0.0)
            return Penalty("max-t", 1.0, t_max, 0.0, b, t_max > b)
        raise ValueError(
            f"unknown penalty {penalty!r}; use one of {', '.join(PENALTIES)} or a positive number "
            "(lambda on the shifted travel times)"
        )
    if isinstance(penalty, bool) or not isinstance(penalty, (int, float, np.integer, np.floating)):
        raise ValueError(
            f"penalty must be one of {', '.join(PENALTIES)} or a positive number, got {penalty!r}"
        )
    lam = float(penalty)
    if not math.isfinite(lam) or lam <= 0:
        raise ValueError(f"a numeric penalty (lambda) must be positive and finite, got {penalty!r}")
    b = bound(c)
    return Penalty("custom", 1.0, lam, c, b, lam > b)


# ------------------------------------------------------------------------ formulation
@dataclass(frozen=True)
class PenaltyQubo:
    """The penalty QUBO (constraints folded in) as plain arrays, for solvers without Amplify.

    Variable ``k`` is ``x[k // m + 1, cells[k % m]]`` (step, target cell), as in
    :class:`QuboFormulation`. Energy: ``offset + sum_k linear[k] x_k + sum_e quad[e] x_row[e]
    x_col[e]`` with ``row[e] < col[e]``.

    Attributes:
        num_variables: ``m ** 2``.
        linear: linear biases, shape ``(num_variables,)``.
        row: first variable of each coupling.
        col: second variable of each coupling.
        quad: coupling biases.
        offset: constant term.
    """

    num_variables: int
    linear: np.ndarray
    row: np.ndarray
    col: np.ndarray
    quad: np.ndarray
    offset: float

    def as_dict(self) -> dict[tuple[int, ...], float]:
        """``{(i, j): bias, (i,): bias, (): offset}``, Amplify's ``Poly.as_dict`` layout."""
        out: dict[tuple[int, ...], float] = {
            (int(i), int(j)): float(b)
            for i, j, b in zip(self.row, self.col, self.quad, strict=True)
        }
        out.update({(int(i),): float(b) for i, b in enumerate(self.linear) if b != 0.0})
        out[()] = self.offset
        return out

    def to_bqm(self) -> dimod.BinaryQuadraticModel:
        """A dimod BINARY ``BinaryQuadraticModel`` with integer labels ``0 .. m**2 - 1``."""
        import dimod

        return dimod.BinaryQuadraticModel.from_numpy_vectors(
            self.linear, (self.row, self.col, self.quad), self.offset, dimod.BINARY
        )

    def energies(self, samples: np.ndarray) -> np.ndarray:
        """QUBO energy of each row of a ``(k, num_variables)`` 0/1 array."""
        x = np.atleast_2d(np.asarray(samples, dtype=np.float64))
        if x.shape[1] != self.num_variables:
            raise ValueError(
                f"samples have {x.shape[1]} variables, the QUBO has {self.num_variables}"
            )
        return self.offset + x @ self.linear + (x[:, self.row] * x[:, self.col]) @ self.quad


@dataclass(frozen=True, eq=False)
class QuboFormulation:
    """The Amplify model of one field, and the map between its variables and tours.

    Attributes:
        field: the field.
        penalty: the resolved weights.
        model: the Amplify ``Model`` (objective ``A * H_dist``, one-hot constraints weighted
            ``lambda``); ``None`` when built for the engine's direct arrays only
            (:meth:`engine_problem`).
        variables: the ``(m, m)`` Amplify ``PolyArray``; row ``r`` is step ``r + 1``.
        cells: target cell (row-major index) of each column, the start left out.
        times: ``(n, n)`` travel times, indexed like ``field.targets``.
        build_time_s: seconds spent building the Amplify model.
    """

    field: Field
    penalty: Penalty
    model: amplify.Model | None
    variables: amplify.PolyArray | None
    cells: tuple[int, ...]
    times: np.ndarray
    build_time_s: float

    @property
    def size(self) -> int:
        """``m``: steps after the start, and targets other than the start."""
        return len(self.cells)

    @property
    def num_variables(self) -> int:
        """``m ** 2``."""
        return self.size**2

    def tour_energy_offset(self) -> float:
        """``A * m * c``: a feasible tour's energy plus this is ``A`` times its flight time."""
        return self.penalty.a * self.size * self.penalty.shift_s

    def _amplify(self) -> tuple[amplify.Model, amplify.PolyArray]:
        if self.model is None or self.variables is None:
            raise ValueError("this formulation was built without its Amplify model")
        return self.model, self.variables

    def engine_problem(self) -> Any:
        """The same QUBO as the engine's arrays (one permutation block), no Amplify model.

        Variable ``r * m + c`` is step ``r + 1`` at ``cells[c]``, as in :meth:`penalty_qubo`;
        a permutation's energy equals the Amplify objective ``A * (L - m c)``.
        """
        from planners.decompose.subqubo import BlockCosts, engine_problem

        n = self.times.shape[0]
        start = int(self.field.target_position[self.field.start])
        others = np.array([k for k in range(n) if k != start], dtype=np.int64)
        shifted = self.times - self.penalty.shift_s
        np.fill_diagonal(shifted, 0.0)
        a = self.penalty.a
        costs = BlockCosts(
            a * shifted[np.ix_(others, others)], a * shifted[start, others], np.zeros(others.size)
        )
        return engine_problem([costs])[0]

    def penalty_qubo(self) -> PenaltyQubo:
        """Export Amplify's own penalty QUBO (``Model.to_unconstrained_poly``) as arrays."""
        model, _ = self._amplify()
        m2 = self.num_variables
        if m2 == 0:
            empty = np.zeros(0, dtype=np.int64)
            return PenaltyQubo(0, np.zeros(0), empty, empty, np.zeros(0), 0.0)
        poly = model.to_unconstrained_poly()
        lookup = self._id_lookup()
        terms = poly.as_dict()
        offset = float(terms.pop((), 0.0))
        if any(len(key) > 2 for key in terms):  # pragma: no cover - quadratic by construction
            raise ValueError("the exported QUBO has a term of degree > 2")
        # A million-term dict is flattened with C-level iterators, not a Python loop per term
        # (the dict keeps insertion order, so keys and values line up).
        keys = list(terms)
        degree = np.fromiter(map(len, keys), dtype=np.int64, count=len(keys))
        biases = np.fromiter(terms.values(), dtype=np.float64, count=len(keys))
        pairs = [key for key in keys if len(key) == 2]
        pair_ids = np.fromiter(chain.from_iterable(pairs), dtype=np.int64, count=2 * len(pairs))
        pair_ids = lookup[pair_ids].reshape(-1, 2)
        quad = biases[degree == 2]
        linear = np.zeros(m2)
        singles = [key[0] for key in keys if len(key) == 1]
        if singles:
            ids = lookup[np.asarray(singles, dtype=np.int64)]
            np.add.at(linear, ids, biases[degree == 1])
        return PenaltyQubo(
            m2,
            linear,
            np.ascontiguousarray(pair_ids.min(axis=1)),
            np.ascontiguousarray(pair_ids.max(axis=1)),
            quad,
            offset,
        )

    def _id_lookup(self) -> np.ndarray:
        """Array mapping an Amplify variable id to its flat index ``r * m + c``."""
        flat = self._amplify()[1].ravel()
        ids = np.fromiter(
            (flat[k].as_variable().id for k in range(self.num_variables)), dtype=np.int64
        )
        lookup = np.full(int(ids.max()) + 1, -1, dtype=np.int64)
        lookup[ids] = np.arange(self.num_variables)
        return lookup

    def decode_values(self, values: Any) -> np.ndarray:
        """An Amplify solution's ``values`` as the ``(m, m)`` 0/1 assignment."""
        return np.rint(np.asarray(self._amplify()[1].evaluate(values), dtype=np.float64)).astype(
            np.int8
        )

    def decode(self, assignment: np.ndarray) -> tuple[int, ...] | None:
        """The tour of a feasible assignment, ``None`` if it breaks a one-hot constraint."""
        return decode_assignment(assignment, self.field.start, self.cells)


def build_formulation(
    field: Field,
    penalty: object = "shifted",
    *,
    max_targets: int = MAX_TARGETS,
    build_model: bool = True,
) -> QuboFormulation:
    """Build the paper's QUBO (off-by-one fixed, start fixed) as an Amplify model.

    ``build_model=False`` skips the Amplify model (0.7 s at 10x10) for callers that solve
    :meth:`QuboFormulation.engine_problem` with the local engine.

    Raises:
        ValueError: not a Field, a bad penalty, or more than ``max_targets`` targets.
    """
    from amplify import Model, VariableGenerator, einsum, one_hot

    if not isinstance(field, Field):
        raise ValueError(f"expected an agri_gym.Field, got {type(field).__name__}")
    max_targets = _check_positive_int(max_targets, "max_targets")
    n = field.n_targets
    if n > max_targets:
        m = n - 1
        raise ValueError(
            f"field {field.name or f'{field.rows}x{field.cols}'} has {n} targets; the QUBO "
            f"accepts at most {max_targets}: it needs (n-1)^2 = {m * m:,} binary variables and "
            f"about (n-1)^3 = {m**3:,} couplings (dense travel times couple every pair of cells "
            "at adjacent steps), which takes gigabytes past 12x12. Use a reference planner "
            "(exact/lkh) for large fields, or raise max_targets knowingly"
        )
    t0 = time.perf_counter()
    times = travel_time_matrix(field)
    start = int(field.target_position[field.start])
    pen = resolve_penalty(penalty, times, start)
    others = np.array([k for k in range(n) if k != start], dtype=np.int64)
    cells = tuple(int(field.targets[k]) for k in others)
    m = len(others)

    shifted = times - pen.shift_s
    np.fill_diagonal(shifted, 0.0)
    if not build_model:
        return QuboFormulation(
            field, pen, None, None, cells, times, build_time_s=time.perf_counter() - t0
        )
    gen = VariableGenerator()
    q = gen.array("Binary", shape=(m, m))
    model = Model()
    if m:
        objective = (q[0] * shifted[start, others]).sum()
        if m >= 2:
            inner = np.ascontiguousarray(shifted[np.ix_(others, others)])
            objective = objective + einsum("ij,ti,tj->", inner, q[:-1], q[1:])
        model = Model(pen.a * objective, pen.lam * (one_hot(q, axis=1) + one_hot(q, axis=0)))
    return QuboFormulation(
        field=field,
        penalty=pen,
        model=model,
        variables=q,
        cells=cells,
        times=times,
        build_time_s=time.perf_counter() - t0,
    )


def assignment_from_tour(tour: Sequence[int], start: int, cells: Sequence[int]) -> np.ndarray:
    """The ``(m, m)`` 0/1 assignment of a tour (start first, every target once)."""
    column = {cell: k for k, cell in enumerate(cells)}
    tour = tuple(int(c) for c in tour)
    if len(tour) != len(cells) + 1 or tour[0] != start or sorted(tour[1:]) != sorted(column):
        raise ValueError(
            f"tour {tour} is not start {start} followed by every other target exactly once"
        )
    out = np.zeros((len(cells), len(cells)), dtype=np.int8)
    for step, cell in enumerate(tour[1:]):
        out[step, column[cell]] = 1
    return out


def decode_assignment(
    assignment: np.ndarray, start: int, cells: Sequence[int]
) -> tuple[int, ...] | None:
    """Tour of a permutation-matrix assignment; ``None`` if any row or column sum is not 1."""
    x = np.asarray(assignment)
    m = len(cells)
    if x.shape != (m, m):
        raise ValueError(f"assignment has shape {x.shape}, expected ({m}, {m})")
    if m and not (np.all(x.sum(axis=0) == 1) and np.all(x.sum(axis=1) == 1)):
        return None
    return (int(start), *(int(cells[int(k)]) for k in np.argmax(x, axis=1)))


def greedy_repair(
    assignment: np.ndarray, start: int, cells: Sequence[int], times: np.ndarray, field: Field
) -> tuple[int, ...]:
    """Make a tour out of any assignment (the opt-in ``repair``).

    Keeps each step's first not-yet-visited cell, then inserts the missing cells one by one
    where they add the least travel time.
    """
    x = np.asarray(assignment)
    pos = field.target_position
    path: list[int] = [int(start)]
    used: set[int] = {int(start)}
    for row in x:
        for k in np.flatnonzero(row):
            cell = int(cells[int(k)])
            if cell not in used:
                path.append(cell)
                used.add(cell)
                break
    for cell in (c for c in cells if c not in used):
        idx = [int(pos[c]) for c in path]
        here = int(pos[cell])
        # Inserting after position p costs T[p, cell] + T[cell, p+1] - T[p, p+1]; at the end the
        # path is open, so appending costs only T[last, cell].
        best_cost, best_at = float(times[idx[-1], here]), len(path)
        for p in range(len(path) - 1):
            cost = times[idx[p], here] + times[here, idx[p + 1]] - times[idx[p], idx[p + 1]]
            if cost < best_cost:
                best_cost, best_at = float(cost), p + 1
        path.insert(best_at, cell)
        used.add(cell)
    return tuple(path)


# --------------------------------------------------------------------------- planner
def _limit(value: object, default: float) -> float:
    limit = check_time_limit(value, default)
    return default if limit is None else limit


def _resolve_backend(backend: str, token: str | None) -> str:
    if backend == "auto":
        return "amplify-ae" if (token or os.environ.get("AMPLIFY_TOKEN")) else "local"
    return backend


class QuboPlanner:
    """The paper's method: the QUBO above, solved by an Amplify client.

    Args:
        backend: ``"local"`` (our engine, :func:`planners.engine_client`), ``"amplify-ae"``
            (Fixstars Amplify AE in the cloud) or ``"auto"`` (AE when a token is given or
            ``AMPLIFY_TOKEN`` is set, else local).
        penalty: see the module docstring (default ``"shifted"``).
        time_limit_s: the solver's time limit L (the paper's 100 ms) when ``plan()`` is called
            without one. ``plan(time_limit_s=X)`` is instead a wall-clock budget for the whole
            call (the planner contract): the solver gets ``X`` less the build time and an
            estimate of the model conversion (:data:`CONVERSION_S_PER_TERM`).
        num_replicas: parallel replicas for the local engine (``None``: its default).
        token: Amplify token (default: ``AMPLIFY_TOKEN``).
        device: the local engine's device (``"auto"``, ``"cpu"``, ``"cuda"``).
        repair: when no returned sample is feasible, greedily repair the best one into a tour
            (labelled ``info["repaired"]``) instead of reporting no tour.
        max_targets: size limit of the formulation (see :data:`MAX_TARGETS`).
        seed: default seed of the local engine (the paper's SA seed 25).
        direct_max_targets: fields with more targets are planned by the decomposition
            (:mod:`planners.decompose`); their default budget is
            :func:`planners.decompose.default_budget_s`.
        fast_path: with the local engine, hand it the QUBO's arrays directly
            (:meth:`QuboFormulation.engine_problem`) instead of the Amplify model; the search
            and the QUBO are the same, only Amplify's conversion (seconds at 10x10) is skipped.
        decompose: :class:`planners.decompose.DecomposeSettings` fields, as a dict.
        polish: ``"2opt"``: the decomposition's classical variant (labelled; default off).
    """

    name = "qubo"
    #: Missions (a finite tank or battery): natively up to
    #: :data:`planners.qubo_mission.MISSION_MAX_TARGETS` targets, route first and split above.
    handles_limits = True

    def __init__(
        self,
        backend: str = "auto",
        penalty: object = "shifted",
        time_limit_s: float = DEFAULT_TIME_LIMIT_S,
        num_replicas: int | None = None,
        token: str | None = None,
        device: str = "auto",
        repair: bool = False,
        max_targets: int = MAX_TARGETS,
        seed: int | None = 25,
        direct_max_targets: int = DIRECT_MAX_TARGETS,
        fast_path: bool = True,
        decompose: dict[str, Any] | None = None,
        polish: str | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
        if token is not None and (not isinstance(token, str) or not token.strip()):
            raise ValueError("token must be a non-empty string (or None to read AMPLIFY_TOKEN)")
        if not isinstance(device, str):
            raise ValueError(f"device must be a string such as 'auto', got {device!r}")
        if not isinstance(repair, bool):
            raise ValueError(f"repair must be a bool, got {repair!r}")
        self.backend = backend
        self.time_limit_s = _limit(time_limit_s, DEFAULT_TIME_LIMIT_S)
        self.num_replicas = (
            None if num_replicas is None else _check_positive_int(num_replicas, "num_replicas")
        )
        # Validate the penalty now, so a typo fails at construction, not at the first plan().
        resolve_penalty(penalty, np.array([[0.0, 1.0], [1.0, 0.0]]), 0)
        self.penalty = penalty
        self.token = token
        self.device = device
        self.repair = repair
        self.max_targets = _check_positive_int(max_targets, "max_targets")
        self.seed = check_seed(seed)
        self.direct_max_targets = _check_positive_int(direct_max_targets, "direct_max_targets")
        if not isinstance(fast_path, bool):
            raise ValueError(f"fast_path must be a bool, got {fast_path!r}")
        self.fast_path = fast_path
        self.decompose = dict(decompose or {})
        self.polish = polish
        self._decompose_settings()  # a bad setting fails here, not at the first plan()

    def _client(self, backend: str, limit_s: float, seed: int | None) -> Any:
        if backend == "local":
            try:
                from planners.engine import engine_client
            except ImportError as exc:
                raise RuntimeError(
                    "the local annealing engine (planners.engine) is not available "
                    f"({exc}); use backend='amplify-ae' with an Amplify token meanwhile"
                ) from exc
            return engine_client(
                time_limit_s=limit_s,
                seed=seed,
                num_replicas=self.num_replicas,
                device=self.device,
            )
        from amplify import AmplifyAEClient

        token = self.token or os.environ.get("AMPLIFY_TOKEN")
        if not token:
            raise ValueError(
                "backend 'amplify-ae' needs an Amplify token: pass token=... or set AMPLIFY_TOKEN "
                "(or use backend='local' for the offline engine)"
            )
        client = AmplifyAEClient()
        client.token = token
        client.parameters.time_limit_ms = timedelta(seconds=limit_s)
        return client

    def _params(self, backend: str, pen: Penalty, limit_s: float, seed: int | None) -> dict:
        return {
            "backend": backend,
            "penalty": pen.as_dict(),
            "time_limit_s": limit_s,
            "num_replicas": self.num_replicas,
            "device": self.device,
            "repair": self.repair,
            "seed": seed,
            "max_targets": self.max_targets,
        }

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Build the QUBO, solve it with the backend, decode the best feasible sample.

        Fields with more than ``direct_max_targets`` targets go to the decomposition
        (:mod:`planners.decompose`), every step of which is a QUBO solved by the same client.
        """
        watch = Stopwatch()
        seed = check_seed(seed) if seed is not None else self.seed
        backend = _resolve_backend(self.backend, self.token)
        if isinstance(field, Field) and field.drone.limited:
            return self._plan_mission(field, seed, time_limit_s, backend, watch)
        turns = isinstance(field, Field) and field.drone.motion == "stop-and-turn"
        if turns and 1 < field.n_targets <= TURN_DIRECT_MAX_TARGETS:
            return self._plan_turns(field, seed, time_limit_s, backend, watch)
        result = self._plan_distance(field, seed, time_limit_s, backend, watch)
        objective = OBJECTIVE_DISTANCE
        if turns:
            objective += " (the field says stop-and-turn; not modelled at this size)"
        return dataclasses.replace(result, info={**result.info, "objective": objective})

    def _plan_mission(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """A mission of sorties: the Amplify mission model on small fields, split above.

        Up to :data:`planners.qubo_mission.MISSION_MAX_TARGETS` targets the model of
        :mod:`planners.qubo_mission`; above, this planner's open path split by
        :func:`planners.split`.
        """
        from planners.qubo_mission import MISSION_MAX_TARGETS, solve

        if field.n_targets > MISSION_MAX_TARGETS or field.n_targets < 3:
            return self._plan_mission_split(field, seed, time_limit_s, backend, watch)
        warm_s = 0.0
        if backend == "local":
            from planners.engine import warmup

            warm_s = warmup("all")
        limit = _limit(time_limit_s, self.time_limit_s)
        budget = limit if time_limit_s is None else limit - watch.wall_s
        deadline = time.perf_counter() + 0.95 * budget
        with watch.solver():
            tour, info = solve(field, lambda s: self._client(backend, s, seed), deadline)
        info.update(
            method="mission model (sorties as slots, tank as less_equal)",
            limits="native: sorties and the tank in the Amplify model (less_equal, integer "
            + (
                "slack, native on Amplify AE"
                if backend == "amplify-ae"
                else "slack penalised by Amplify for the local engine"
            )
            + "); the battery checked on decoding (not in the model)",
            objective="mission time: legs + turnarounds ("
            + ("exact" if field.drone.motion == "paper" else "distance proxy; ranked exactly")
            + ")",
            warmup_s=warm_s,
            params={"backend": backend, "time_limit_s": limit, "seed": seed},
        )
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

    def _plan_mission_split(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """Above the mission model: sweep sectors, each a loop by the decomposition, split.

        :func:`planners.sweep.sweep_mission` with loops from
        :func:`planners.decompose.decompose` (``closed=True``: every step a QUBO solved by this
        planner's client); the open path split (route first, split second) only if the sweep
        gives nothing valid.
        """
        from planners.decompose import default_budget_s
        from planners.limits import route_first_split_second
        from planners.sweep import DecompositionLoops, sweep_mission

        budget = check_time_limit(time_limit_s, None) or default_budget_s(field.n_targets)
        solver = self._decompose_solver(backend)
        settings = self._decompose_settings()
        plan_loop = DecompositionLoops(solver, settings, 0 if seed is None else seed)
        deadline = watch.started + 0.95 * budget
        with watch.solver():
            tour, info = sweep_mission(field, plan_loop, deadline=deadline)
        info.update(
            method="sweep sectors, each a loop by the QUBO decomposition, then planners.split",
            limits="cluster first (sweep sectors of equal dose), route each sector as a loop "
            "(the decomposition, closed), split second (planners.split)",
            params={
                "backend": backend,
                "time_limit_s": budget,
                "seed": seed,
                "decompose": settings.as_dict(),
            },
            loop_subproblems=plan_loop.records,
        )
        solver_s = plan_loop.solver_s
        if tour:
            return PlanResult(tour, watch.wall_s, solver_s, self.name, info)

        def plan_open(fld: Field, **kwargs: Any) -> PlanResult:
            return QuboPlanner.plan(self, fld, **kwargs)

        left = max(0.05, budget - watch.wall_s)
        result = route_first_split_second(plan_open, field, seed=seed, time_limit_s=left)
        fallback = {**result.info, "sweep": info.get("sweep"), "method": "open path, split"}
        return dataclasses.replace(result, wall_time_s=watch.wall_s, info=fallback)

    def _plan_turns(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """The degree-3 stop-and-turn model through ``amplify.solve`` (any Amplify client).

        A quadratic client (the local engine) gets Amplify's ``IshikawaKZFD`` quadratisation
        (one auxiliary binary per degree-3/4 term; exact as a minimum over the auxiliary, so no
        penalty weight). Amplify's default, ``Substitute`` (an auxiliary per product of two
        variables, held by a penalty), found the optimum far less often here (docs/turns.md).
        """
        import amplify

        from agri_gym.motion import tour_time_s
        from planners.decompose.turns import build_turn_qubo

        warm_s = 0.0
        if backend == "local":
            from planners.engine import warmup

            # kernel loading, once per process: counts against the budget, as in the
            # decomposition (the call's wall time is the contract)
            warm_s = warmup("all")
        limit = _limit(time_limit_s, self.time_limit_s)
        tq = build_turn_qubo(field)
        # Amplify's conversion and quadratisation, and the decoding, around the search
        reserve = 0.05 + 4e-6 * (tq.n_cubic + tq.size**3)
        spent = watch.wall_s
        solver_limit = limit if time_limit_s is None else max(0.1 * limit, limit - spent - reserve)
        replicas = self.num_replicas
        if backend == "local" and replicas is None:
            # measured on small obstacle fields: 8 replicas miss optima that 32 find in 2 s
            self.num_replicas = TURN_REPLICAS
        try:
            client = self._client(backend, solver_limit, seed)
        finally:
            self.num_replicas = replicas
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
        if best is None:
            info["feasible"] = False
            return PlanResult((), watch.wall_s, call_s, self.name, info)
        info.update(feasible=True, energy=best[1], energy_offset_s=tq.offset_s)
        tour = tuple(int(c) for c in field.targets[best[2]])
        return PlanResult(tour, watch.wall_s, _execution_time_s(result, call_s), self.name, info)

    def _plan_distance(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """The paper's distance QUBO, direct or by the decomposition."""
        if isinstance(field, Field) and field.n_targets > self.direct_max_targets:
            return self._plan_decomposed(field, seed, time_limit_s, backend, watch)
        limit = _limit(time_limit_s, self.time_limit_s)
        direct = backend == "local" and self.fast_path
        form = build_formulation(
            field, self.penalty, max_targets=self.max_targets, build_model=not direct
        )
        params = self._params(backend, form.penalty, limit, seed)
        params["fast_path"] = direct
        base_info: dict[str, Any] = {
            "params": params,
            "num_variables": form.num_variables,
            "build_time_s": form.build_time_s,
            "method": "direct",
        }
        if form.size == 0:
            return PlanResult(
                (field.start,),
                watch.wall_s,
                0.0,
                self.name,
                {**base_info, "feasible": True, "repaired": False},
            )
        if direct:
            return self._solve_direct(form, watch, limit, time_limit_s, seed, params, base_info)
        import amplify

        solver_limit = limit if time_limit_s is None else _solver_share(limit, watch.wall_s, form)
        params["solver_time_limit_s"] = solver_limit
        client = self._client(backend, solver_limit, seed)
        t0 = time.perf_counter()
        try:
            result = amplify.solve(form._amplify()[0], client, filter_solution=False)
        except RuntimeError as exc:
            if backend != "amplify-ae":
                raise
            raise AmplifyCloudError(
                f"Amplify AE failed: {exc}. Check network access to the Amplify cloud and that the "
                "token (token=... or AMPLIFY_TOKEN) is valid (get one at amplify.fixstars.com); "
                "or plan offline with backend='local'"
            ) from exc
        call_s = time.perf_counter() - t0
        solver_s = _execution_time_s(result, call_s)
        assignments = [form.decode_values(sol.values) for sol in result.solutions]
        objectives = [float(sol.objective) for sol in result.solutions]
        found = [_seconds(getattr(sol, "time", None)) for sol in result.solutions]
        tour, info = select_tour(form, assignments, objectives, repair=self.repair, found_s=found)
        info.update(base_info, solve_call_s=call_s)
        return PlanResult(tour, watch.wall_s, solver_s, self.name, info)

    def _solve_direct(
        self,
        form: QuboFormulation,
        watch: Stopwatch,
        limit: float,
        time_limit_s: float | None,
        seed: int | None,
        params: dict[str, Any],
        base_info: dict[str, Any],
    ) -> PlanResult:
        """The local engine on the formulation's arrays (no Amplify model conversion)."""
        t0 = time.perf_counter()
        problem = form.engine_problem()
        convert_s = time.perf_counter() - t0
        if time_limit_s is None:
            solver_limit = limit
        else:
            # What is left after building, less the engine's own set-up outside its search
            # (packing, dense tables, final energies: ~0.15 s for the 1.9 M couplings of 10x10
            # on the loaded 2-core box, i.e. ~8e-8 s a coupling) and the decoding.
            reserve = 0.003 + 8e-8 * problem.nnz
            solver_limit = max(0.1 * limit, limit - watch.wall_s - reserve)
        params["solver_time_limit_s"] = solver_limit
        client = self._client("local", solver_limit, seed)
        t1 = time.perf_counter()
        res = client.solve_problem(problem)
        call_s = time.perf_counter() - t1
        m = form.size
        _, first = np.unique(res.states, axis=0, return_index=True)
        keep = sorted(first.tolist())
        assignments = [res.states[i, : m * m].reshape(m, m) for i in keep]
        objectives = [float(res.energies[i]) for i in keep]
        found = [float(res.found_s[i]) for i in keep]
        tour, info = select_tour(form, assignments, objectives, repair=self.repair, found_s=found)
        info.update(base_info, solve_call_s=call_s, convert_s=convert_s)
        return PlanResult(tour, watch.wall_s, res.search_s, self.name, info)

    def _plan_decomposed(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        from planners.decompose import decompose, default_budget_s

        budget = check_time_limit(time_limit_s, None) or default_budget_s(field.n_targets)
        solver = self._decompose_solver(backend)
        settings = self._decompose_settings()
        # The budget is the whole call's; what was spent before the decomposition started is
        # taken off it, and 5% stays back for a round that a loaded machine stretches (1.23 s
        # for a 1 s budget at 20x20 was measured under load without it).
        tour, info = decompose(
            field,
            solver,
            time_limit_s=max(1e-3, 0.95 * budget - watch.wall_s),
            seed=0 if seed is None else seed,
            settings=settings,
        )
        info.update(
            feasible=True,
            repaired=False,
            method="decomposition",
            params={
                "backend": backend,
                "time_limit_s": budget,
                "seed": seed,
                "direct_max_targets": self.direct_max_targets,
                "decompose": settings.as_dict(),
            },
        )
        solver_s = float(info["subproblems"]["solver_s"])
        return PlanResult(tour, watch.wall_s, solver_s, self.name, info)

    def _decompose_solver(self, backend: str) -> Any:
        """The decomposition's sub-QUBO solver: the local engine (warmed up) or this client."""
        from planners.decompose import AmplifySolver, EngineSolver

        if backend == "local":
            from planners.engine import warmup

            warmup("dense")  # kernel loading counts against the budget, before it is split
            return EngineSolver(num_replicas=self.num_replicas, device=self.device)
        return AmplifySolver(lambda lim, sd: self._client(backend, lim, sd))

    def _decompose_settings(self) -> Any:
        from planners.decompose import make_settings

        return make_settings(self.decompose, self.polish)


#: Seconds per QUBO term that Amplify's model conversion and the client's own conversion take
#: around the search (measured here with the local engine: 6x6 ~0.1 s, irregular 8x8 ~0.5 s).
CONVERSION_S_PER_TERM = 2.5e-6


def _solver_share(budget_s: float, spent_s: float, form: QuboFormulation) -> float:
    """The solver's time limit inside a wall-clock budget for the whole ``plan()``."""
    m = form.size
    reserve = 0.005 + CONVERSION_S_PER_TERM * (2 * m * m * (m - 1) + m * m)
    # Never below a tenth of the budget: a search of zero length returns nothing useful.
    return max(0.1 * budget_s, budget_s - spent_s - reserve)


def select_tour(
    form: QuboFormulation,
    assignments: Sequence[np.ndarray],
    objectives: Sequence[float],
    *,
    repair: bool = False,
    found_s: Sequence[float] | None = None,
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """Pick the tour to report from a solver's samples.

    The feasible sample of lowest objective wins. With none feasible the result is no tour
    (``info["feasible"]`` False) unless ``repair``: then the sample of lowest penalised energy
    is greedily repaired and labelled ``info["repaired"]``. ``found_s`` (when the solver
    found each sample, on its own clock) gives ``info["found_s"]`` of the winner.
    """
    decoded = [form.decode(x) for x in assignments]
    feasible = [
        (obj, tour, k)
        for k, (obj, tour) in enumerate(zip(objectives, decoded, strict=True))
        if tour is not None
    ]
    info: dict[str, Any] = {
        "num_solutions": len(decoded),
        "feasible_fraction": len(feasible) / len(decoded) if decoded else 0.0,
    }
    if feasible:
        energy, tour, index = min(feasible, key=lambda item: item[0])
        info.update(feasible=True, repaired=False, energy=energy)
        if found_s is not None:
            info["found_s"] = found_s[index]
        return tour, info
    if assignments and repair:
        lam = form.penalty.lam
        energies = [
            obj + lam * float(((1 - x.sum(0)) ** 2).sum() + ((1 - x.sum(1)) ** 2).sum())
            for obj, x in zip(objectives, assignments, strict=True)
        ]
        best = assignments[int(np.argmin(energies))]
        tour = greedy_repair(best, form.field.start, form.cells, form.times, form.field)
        info.update(feasible=True, repaired=True, sample_feasible=False)
        return tour, info
    info.update(feasible=False, repaired=False)
    return (), info


def _seconds(value: object) -> float:
    return value.total_seconds() if isinstance(value, timedelta) else math.nan


def _execution_time_s(result: amplify.Result, fallback_s: float) -> float:
    """The solver's own execution time, or the solve call's duration if it reports none."""
    value = getattr(result, "execution_time", None)
    if isinstance(value, timedelta):
        seconds = value.total_seconds()
        if seconds > 0:
            return seconds
    return fallback_s
