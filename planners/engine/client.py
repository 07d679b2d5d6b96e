"""The engine as an Amplify custom client (``amplify.CustomClientProtocol``, amplify >= 1.3).

How Amplify talks to it (checked against amplify 1.7.3):

* ``acceptable_degrees`` declares a quadratic binary objective and *linear* binary equality
  constraints. Amplify then hands linear equalities over as they are (their ``penalty`` is the
  zero polynomial) and converts everything else itself: other variable types to binaries,
  higher degrees by quadratisation, inequalities to penalty polynomials (``penalty`` set).
* ``solve(objective, constraints)`` gets the intermediate model: variables numbered
  ``0 .. N-1`` (``Poly.as_dict()`` keys are tuples of those ids). It must return an object with
  ``_solutions`` (a list of ``(values indexed by variable id, time found)``),
  ``_response_time`` and ``_execution_time``; Amplify decodes the values, computes each
  solution's objective and checks feasibility against the *original* constraints itself.

Constraint handling: an equality ``a * sum(x) == a`` (a one-hot) becomes a native group; other
linear equalities ``p == b`` become ``weight * (p - b)^2``; a constraint that Amplify sent with a
penalty polynomial adds ``weight * penalty``. Native groups are kept satisfied by the moves, so
the weight of a one-hot only matters if its group cannot be kept natively (see
:mod:`planners.engine.problem`).

Times: ``execution_time`` is the engine's search (the part bounded by ``time_limit_s``);
``response_time`` is the whole ``solve`` call, conversion of the polynomials included.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any

import numpy as np

from agri_gym.checks import check_positive_int
from planners.engine.anneal import anneal
from planners.engine.problem import QuboProblem, build_problem
from planners.engine.run import EngineResult, check_engine_params, finish, first_distinct

__all__ = ["EngineClient", "EngineClientResult", "pool_reads", "problem_from_amplify", "read_seed"]

ENGINE_VERSION = "agrispray-engine 0.1"


@dataclass(frozen=True)
class EngineClientResult:
    """What the client returns to Amplify (``amplify.CustomClientResultProtocol``).

    Also available afterwards as ``result.client_result`` on the Amplify result.
    """

    engine: EngineResult
    solutions: tuple[tuple[list[float], timedelta], ...]
    response_s: float
    convert_s: float
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def _solutions(self) -> list[tuple[list[float], timedelta]]:
        return list(self.solutions)

    @property
    def _response_time(self) -> timedelta:
        return timedelta(seconds=self.response_s)

    @property
    def _execution_time(self) -> timedelta:
        return timedelta(seconds=self.engine.search_s)


@dataclass
class EngineParameters:
    """The client's settings (Amplify's ``client.parameters``); validated on every solve."""

    time_limit_s: float | None = 1.0
    num_sweeps: int | None = None
    num_replicas: int | None = None
    num_temps: int | None = None
    seed: int | None = 0
    device: str = "auto"
    max_solutions: int | None = None
    num_reads: int = 1
    options: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-serialisable view."""
        return {
            "time_limit_s": self.time_limit_s,
            "num_sweeps": self.num_sweeps,
            "num_replicas": self.num_replicas,
            "num_temps": self.num_temps,
            "seed": self.seed,
            "device": self.device,
            "max_solutions": self.max_solutions,
            "num_reads": self.num_reads,
            **self.options,
        }


class EngineClient:
    """Amplify custom client running the local parallel annealing engine.

    Args:
        time_limit_s: search budget in seconds (best-so-far returned at the deadline).
        num_sweeps: work bound (sweeps per replica); makes results exactly reproducible.
        num_replicas: replicas (default: 8 or 16 on CPU, see
            :func:`planners.engine.anneal.default_replicas`; 1024 on CUDA).
        num_temps: temperatures per parallel-tempering ladder.
        seed: the only source of randomness.
        device: ``"auto"``, ``"cpu"``, ``"torch"`` or ``"cuda"``.
        max_solutions: return at most this many (best) replica states to Amplify.
        num_reads: independent searches, each with its own seed (read 0 uses ``seed``, read
            ``k`` a seed derived from ``(seed, k)``), their states pooled best first; with a
            time limit each read gets an equal share of it. With ``num_sweeps`` the pooled
            result is the same on every run, machine and thread count.
        **options: passed to :func:`planners.engine.anneal` (``beta_range``, ``move_mix``,
            ``sweeps_per_round``, ``max_segment``).

    Raises:
        ValueError: a bad setting, named in the message.
    """

    def __init__(
        self,
        *,
        time_limit_s: float | None = 1.0,
        num_sweeps: int | None = None,
        num_replicas: int | None = None,
        num_temps: int | None = None,
        seed: int | None = 0,
        device: str = "auto",
        max_solutions: int | None = None,
        num_reads: int = 1,
        **options: Any,
    ) -> None:
        allowed = {"beta_range", "move_mix", "sweeps_per_round", "max_segment", "mode"}
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise ValueError(f"unknown engine option(s) {unknown}; known: {sorted(allowed)}")
        self.parameters = EngineParameters(
            time_limit_s=time_limit_s,
            num_sweeps=num_sweeps,
            num_replicas=num_replicas,
            num_temps=num_temps,
            seed=seed,
            device=device,
            max_solutions=max_solutions,
            num_reads=num_reads,
            options=dict(options),
        )
        self._validate()

    def _validate(self) -> None:
        p = self.parameters
        check_engine_params(
            time_limit_s=p.time_limit_s,
            num_sweeps=p.num_sweeps,
            num_replicas=p.num_replicas,
            seed=p.seed,
            device=p.device,
        )
        if p.max_solutions is not None and (
            isinstance(p.max_solutions, bool)
            or not isinstance(p.max_solutions, int)
            or p.max_solutions <= 0
        ):
            raise ValueError(f"max_solutions must be a positive int, got {p.max_solutions!r}")
        check_positive_int(p.num_reads, "num_reads")

    @property
    def acceptable_degrees(self) -> Any:
        """Quadratic binary objective; linear binary equalities natively (one-hot groups)."""
        import amplify

        return amplify.AcceptableDegrees(
            objective={amplify.VariableType.Binary: amplify.Degree.Quadratic},
            equality_constraints={amplify.VariableType.Binary: amplify.Degree.Linear},
        )

    @property
    def version(self) -> str:
        """Engine version string."""
        return ENGINE_VERSION

    def __repr__(self) -> str:
        return f"EngineClient({self.parameters.as_dict()})"

    def solve_problem(
        self, problem: QuboProblem, initial_state: np.ndarray | None = None
    ) -> EngineResult:
        """Run the engine with this client's settings on a ready :class:`QuboProblem`.

        The fast path for callers that build the engine's arrays themselves (the path QUBOs of
        :mod:`planners.qubo` and :mod:`planners.decompose`): the same search that
        ``amplify.solve(model, client)`` runs, without Amplify's model conversion and the
        dict export (0.9 s + 2.4 s of a 1 s budget on the 10x10 path QUBO).
        """
        self._validate()
        return self._search(problem, initial_state)

    def _search(self, problem: QuboProblem, initial_state: np.ndarray | None) -> EngineResult:
        """``num_reads`` runs of :func:`anneal`, pooled (one run when ``num_reads`` is 1)."""
        p = self.parameters
        reads = int(p.num_reads)
        seed = 0 if p.seed is None else int(p.seed)
        limit = None if p.time_limit_s is None else float(p.time_limit_s) / reads
        results = [
            anneal(
                problem,
                time_limit_s=limit,
                num_sweeps=p.num_sweeps,
                num_replicas=p.num_replicas,
                num_temps=p.num_temps,
                seed=read_seed(seed, k),
                device=p.device,
                initial_state=initial_state,
                **p.options,
            )
            for k in range(reads)
        ]
        return results[0] if reads == 1 else pool_reads(problem, results)

    def solve(
        self, objective: Any, constraints: Any | None, dry_run: bool = False
    ) -> EngineClientResult | None:
        """Solve the intermediate model Amplify passes; see the module docstring."""
        t0 = time.perf_counter()
        self._validate()
        problem, n_vars = problem_from_amplify(objective, constraints)
        convert_s = time.perf_counter() - t0
        if dry_run:
            return None
        p = self.parameters
        result = self._search(problem, None)
        keep = result.states.shape[0] if p.max_solutions is None else p.max_solutions
        # Identical states found by several replicas are reported once.
        sols = tuple(
            (
                result.states[i, :n_vars].astype(np.float64).tolist(),
                timedelta(seconds=float(result.found_s[i])),
            )
            for i in first_distinct(result.states[:keep])
        )
        return EngineClientResult(
            engine=result,
            solutions=sols,
            response_s=time.perf_counter() - t0,
            convert_s=convert_s,
            info={
                "n_vars": n_vars,
                "nnz": problem.nnz,
                "blocks": [b.size for b in problem.blocks],
                "one_way_groups": len(problem.groups),
                "free_vars": int(problem.free.size),
                "fixed_vars": int(problem.fixed.size),
                "penalized_groups": len(problem.penalized_groups),
                "params": result.params,
            },
        )


def read_seed(seed: int, k: int) -> int:
    """The seed of read ``k``: ``seed`` itself for read 0, else one derived from both."""
    if k == 0:
        return seed
    return int(np.random.SeedSequence([seed, k]).generate_state(1, dtype=np.uint32)[0])


def pool_reads(problem: QuboProblem, results: list[EngineResult]) -> EngineResult:
    """The states of several reads as one result: best first, times from the first start."""
    offsets = np.cumsum([0.0, *(r.search_s for r in results[:-1])])
    states = np.concatenate([r.states for r in results])
    found = np.concatenate([r.found_s + off for r, off in zip(results, offsets, strict=True)])
    reads = [
        {"seed": r.params.get("seed"), **{k: r.params.get(k) for k in READ_KEYS}} for r in results
    ]
    params = {**results[0].params, "num_reads": len(results), "reads": reads}
    for key in ("rounds", "sweeps_per_replica", "replica_sweeps", "moves"):
        params[key] = int(sum(int(r.params.get(key, 0)) for r in results))
    # ties in energy: read by read, each read's own (deterministic) order
    rank = np.concatenate([np.arange(r.states.shape[0]) for r in results])
    read = np.repeat(np.arange(len(results)), [r.states.shape[0] for r in results])
    return finish(
        problem,
        states,
        found,
        sum(r.sweeps for r in results),
        float(sum(r.search_s for r in results)),
        float(sum(r.setup_s for r in results)),
        results[0].device,
        params,
        found_round=read * (rank.max(initial=0) + 1) + rank,
    )


#: What each read of a pooled result reports of its own.
READ_KEYS = ("rounds", "sweeps_per_replica", "stopped_by", "beta_range")


def _terms(poly: Any) -> tuple[float, list[tuple[int, ...]], np.ndarray]:
    """(constant, keys of degree >= 1, their coefficients) of an Amplify Poly."""
    d = poly.as_dict()
    const = float(d.pop((), 0.0))
    keys = list(d.keys())
    vals = np.fromiter(d.values(), dtype=np.float64, count=len(keys))
    return const, keys, vals


def problem_from_amplify(objective: Any, constraints: Any | None) -> tuple[QuboProblem, int]:
    """Turn Amplify's (objective, constraints) into a :class:`QuboProblem`.

    Returns the problem and the number of variables Amplify expects values for.

    Raises:
        ValueError: a term of degree > 2 or a constraint form the engine cannot take.
    """
    const, keys, vals = _terms(objective)
    lin_i: list[np.ndarray] = []
    lin_v: list[np.ndarray] = []
    quad_i: list[np.ndarray] = []
    quad_j: list[np.ndarray] = []
    quad_v: list[np.ndarray] = []
    n_vars = 0

    def add_poly(keys: list[tuple[int, ...]], vals: np.ndarray, scale: float) -> int:
        if not keys:
            return 0
        lens = np.fromiter(map(len, keys), dtype=np.int64, count=len(keys))
        if lens.max() > 2:
            raise ValueError("the engine takes quadratic models only (a term has degree > 2)")
        # One C-level pass flattens every key; each term's ids start at its offset.
        flat = np.fromiter(
            itertools.chain.from_iterable(keys), dtype=np.int64, count=int(lens.sum())
        )
        start = np.cumsum(lens) - lens
        one = lens == 1
        two = lens == 2
        if np.any(one):
            lin_i.append(flat[start[one]])
            lin_v.append(scale * vals[one])
        if np.any(two):
            quad_i.append(flat[start[two]])
            quad_j.append(flat[start[two] + 1])
            quad_v.append(scale * vals[two])
        return int(flat.max()) + 1

    n_vars = max(n_vars, add_poly(keys, vals, 1.0))
    groups: list[np.ndarray] = []
    weights: list[float] = []
    for c in constraints or []:
        poly, op, rhs = c.conditional
        weight = float(c.weight)
        penalty = c.penalty
        c_const, c_keys, c_vals = _terms(poly)
        for k in c_keys:
            n_vars = max(n_vars, max(k) + 1)
        p_const, p_keys, p_vals = _terms(penalty)
        if p_keys:
            const += weight * p_const
            n_vars = max(n_vars, add_poly(p_keys, p_vals, weight))
            continue
        if op != "EQ":
            raise ValueError(f"constraint {c} came without a penalty; the engine cannot take it")
        if any(len(k) != 1 for k in c_keys):
            raise ValueError(f"constraint {c} is not linear; the engine cannot take it")
        b = float(rhs) - c_const
        idx = np.asarray([k[0] for k in c_keys], dtype=np.int64)
        if c_vals.size and np.all(c_vals == c_vals[0]) and b == c_vals[0] and b != 0:
            groups.append(idx)
            weights.append(weight)
            continue
        # weight * (sum a_i x_i - b)^2 with x_i^2 = x_i.
        a = c_vals
        const += weight * b * b
        lin_i.append(idx)
        lin_v.append(weight * (a * a - 2.0 * b * a))
        ii, jj = np.triu_indices(idx.size, k=1)
        quad_i.append(idx[ii])
        quad_j.append(idx[jj])
        quad_v.append(weight * 2.0 * a[ii] * a[jj])

    def cat(parts: list[np.ndarray], dtype: type) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)

    problem = build_problem(
        n_vars,
        const=const,
        linear=(cat(lin_i, np.int64), cat(lin_v, np.float64)),
        quadratic=(cat(quad_i, np.int64), cat(quad_j, np.int64), cat(quad_v, np.float64)),
        one_hot=groups,
        one_hot_weights=weights,
    )
    return problem, n_vars
