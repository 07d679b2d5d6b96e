"""RL planner: a MaskablePPO policy (sb3-contrib) rolled out in the AgriSpray env.

One policy serves every field that fits its canvas: it was trained on
``AgriSprayRandom-v0``-style random fields (rectangles and irregular fields, 3x3 .. 8x8) by
``scripts/train_rl.py``, which ships the weights in ``planners/rl/weights/``. Bigger fields are
flown by crops of the policy's view (:mod:`planners.rl.rollout`).
"""

from __future__ import annotations

import json
import numbers
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agri_gym.checks import check_seed, check_time_limit
from agri_gym.costs import out_and_back_times_s, tour_time_s
from agri_gym.field import Field
from agri_gym.tour import score_tour
from planners.base import PlanResult, Stopwatch, check_polish
from planners.missions.route_first import route_first_split_second
from planners.missions.splitting import split, split_time_s
from planners.rl.policy import (
    PHYSICS_WEIGHTS,
    check_device,
    check_metadata,
    load_model,
    model_canvas,
    model_observation,
    weights_label,
    weights_path,
)
from planners.rl.polish import PathPolish, polish_reserve_s, warm_polish
from planners.rl.rollout import (
    BIG_CROPS,
    CROP,
    PHYSICS_SHARE,
    SAMPLE_TEMPERATURE,
    check_crop,
    crop_rollout,
    physics_rollout,
    physics_rollout_estimate_s,
    rollout,
)
from planners.search.turn_descent import TurnDescent
from planners.search.turn_kicks import FIRST_KICK_ROUND_S, TurnKicks, fewest_targets

__all__ = ["DEFAULT_KICK_SHARE", "RLPlanner"]

#: The share of a physics plan's time after its greedy rollout and descent given to kicks.
DEFAULT_KICK_SHARE = 0.5
#: The fewest targets a kick can change (:class:`planners.search.TurnKicks`).
KICKABLE = fewest_targets()
#: A slice of kicks lasts this many of the field's splits (each slice's path is split)...
KICK_SLICE_SPLITS = 10
#: ... and at least this many seconds.
KICK_SLICE_S = 1.0


class RLPlanner:
    """Plan a tour with the trained MaskablePPO policy.

    Args:
        weights: path to a model saved by ``scripts/train_rl.py``; ``None``: the shipped
            policies, ``planners/rl/weights/agrispray_maskppo.zip`` (the canvas policy, trained
            under the paper's model) and, where shipped, ``agrispray_physics.zip`` (the physics
            policy) for fields flown stop-and-turn or with a tank or battery.
        device: torch device, ``"auto"`` (CUDA when present), ``"cpu"``, ``"cuda"``, ``"cuda:N"``.
        threads: torch CPU threads during a rollout. 1 by default: a rollout is one batch-1
            forward pass of an 8x8 conv net per step, where extra threads only add
            synchronisation (measured here: 0.1 s vs 2.8 s per 8x8 rollout with 2 threads on
            busy shared cores). ``None`` leaves torch's own setting.

        crop: on a field larger than the policy's canvas, the side of the egocentric crop the
            policy sees each step (:func:`crop_rollout`; 17 by default; canvas policies only).
        strict_physics: raise a ``ValueError`` instead of warning when a field's physics (motion
            model, tank or battery) is not what the policy was trained under (its metadata's
            ``"physics"``).
        polish: ``"local-search"`` (the default): the canvas policy's best open
            path ends with the shared 2-opt / or-opt descent (:mod:`planners.rl.polish`, kept only
            where the field's own flight time says it is faster, then the turn-aware one where
            the drone stops to turn; ``info["polish"]``); ``None``:
            the policy's tour as rolled out (the labelled variant ``rl-policy``). With the
            default, a physics policy's rollouts (sorties inside) start the turn-aware descent
            of their visiting order (:class:`planners.search.TurnDescent`), which the exact
            split cuts into sorties; kept where faster (``info["resplit"]``,
            ``info["descent_moves"]``).
        kick_share: with a time limit and the default polish, the share of the time left after
            a physics policy's greedy rollout and its descent that goes, at the end, to kicks
            out of the best order's local optimum (:class:`planners.search.TurnKicks`, seeded
            by ``seed``; ``info["kicks"]``); the sampled rollouts get the rest, and all of it
            where nothing can be kicked (``polish=None``, fewer than :data:`KICKABLE`
            targets). 0 keeps only the rollouts.

    A physics policy (trained on ``observation="physics"``, :func:`physics_rollout`) flies the
    field's motion model and sorties itself (``handles_limits``): its action set holds the
    return to the station. With a time limit it keeps rolling out (greedy first, then sampled
    at :data:`SAMPLE_TEMPERATURE`) while another rollout and its descent fit in the share the
    kicks leave (``kick_share``), then kicks the best order, keeping the tour with the least
    ``score_tour(...).mission_time_s``; ``info["policy"]`` says which policy
    planned. The policy chooses where the descent starts: from the physics policy's rollouts
    it ends nearer the best other planner than from the canvas policy's (docs/rl.md).

    A field that fits the canvas is rolled out in the env exactly as the policy was trained. A
    larger one (any size: the network is fully convolutional, :func:`cell_logits`) is rolled
    out on an egocentric crop that the policy takes for its field. The rollout is
    deterministic (arg-max over the masked logits), so ``seed`` does not change the tour; it is
    validated for the common interface. A rollout takes one forward pass per target
    (milliseconds); if ``time_limit_s`` runs out on a big field, the targets left are appended
    nearest first and ``info["appended_after_deadline"]`` counts them.
    """

    name = "rl"

    def __init__(
        self,
        weights: str | Path | None = None,
        device: str = "auto",
        threads: int | None = 1,
        crop: int = CROP,
        strict_physics: bool = False,
        polish: str | None = "local-search",
        kick_share: float = DEFAULT_KICK_SHARE,
    ) -> None:
        self.weights = weights_path(weights)
        self.device = check_device(device)
        if threads is not None and (
            isinstance(threads, bool) or not isinstance(threads, int) or threads <= 0
        ):
            raise ValueError(f"threads must be None or a positive int, got {threads!r}")
        self.threads = threads
        self.crop = check_crop(crop)
        if not isinstance(strict_physics, bool):
            raise ValueError(f"strict_physics must be a bool, got {strict_physics!r}")
        self.strict_physics = strict_physics
        self.polish = check_polish(polish)
        share = float(kick_share) if isinstance(kick_share, numbers.Real) else -1.0
        if isinstance(kick_share, bool) or not 0.0 <= share <= 1.0:
            raise ValueError(f"kick_share must be a number in [0, 1], got {kick_share!r}")
        self.kick_share = share
        if self.polish == "2opt":
            raise ValueError(
                "polish must be None or 'local-search' for rl (2-opt and or-opt together), "
                "got '2opt'"
            )
        if self.polish is not None:
            warm_polish()  # its kernels load here, not inside a plan()'s budget
        meta_path = self.weights.with_suffix(".json")
        raw = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        self.metadata: dict[str, Any] = check_metadata(raw, meta_path)
        self.model = load_model(self.weights, self.device)
        self.canvas = model_canvas(self.model)
        self.observation = model_observation(self.model)
        # the shipped physics policy, for the fields whose physics the canvas one lacks
        self.physics_weights = (
            PHYSICS_WEIGHTS if weights is None and PHYSICS_WEIGHTS.is_file() else None
        )
        self._physics: tuple[Any, dict[str, Any]] | None = None
        # a physics policy plans its sorties itself (planners.make does not split its tours)
        self.handles_limits = self.observation == "physics" or self.physics_weights is not None

    def flies_physics_policy(self, field: Field) -> bool:
        """Whether ``field`` is planned by the shipped physics policy, not this planner's own.

        Its own (the canvas policy by default) plans the paper's motion without a tank or
        battery, and every field where no physics policy is shipped or ``weights`` were given.
        """
        drone = field.drone
        return self.physics_weights is not None and (drone.motion != "paper" or drone.limited)

    def _policy_for(self, field: Field) -> tuple[Any, dict[str, Any], Path]:
        """The model, metadata and weights that plan ``field``."""
        if self.physics_weights is None or not self.flies_physics_policy(field):
            return self.model, self.metadata, self.weights
        if self._physics is None:
            meta_path = self.physics_weights.with_suffix(".json")
            meta = check_metadata(json.loads(meta_path.read_text()), meta_path)
            self._physics = (load_model(self.physics_weights, self.device), meta)
        return (*self._physics, self.physics_weights)

    def check_physics(
        self, field: Field, metadata: dict[str, Any] | None = None, weights: Path | None = None
    ) -> str | None:
        """What of ``field``'s physics the policy was not trained for (a warning), or None.

        Raises:
            ValueError: with ``strict_physics``, instead of the warning.
        """
        trained = (self.metadata if metadata is None else metadata)["physics"]
        drone = field.drone
        wrong = []
        if drone.motion not in trained.get("motion", ["paper"]):
            wrong.append(f"motion {drone.motion!r} (trained: {', '.join(trained['motion'])})")
        if drone.limited and not trained.get("sorties", False):
            wrong.append("a tank or battery (trained without sorties)")
        if not wrong:
            return None
        text = (
            f"the RL policy {weights_label(weights or self.weights)} was not trained for this "
            f"field's "
            f"{' and '.join(wrong)}; its tours may be far from the best (retrain with "
            "`python scripts/train_rl.py`)"
        )
        if self.strict_physics:
            raise ValueError(text)
        warnings.warn(text, UserWarning, stacklevel=3)
        return text

    def _plan_physics(
        self, model: Any, field: Field, seed: int | None, limit: float | None, watch: Stopwatch
    ) -> tuple[tuple[int, ...], dict[str, Any]]:
        """A physics policy in the env: greedy, then sampled rollouts while the budget lasts.

        With the default polish each rollout's visiting order is the start of the turn-aware
        descent (:class:`planners.search.TurnDescent`, priced by the motion model's terms) and
        is cut into sorties by the exact split (:func:`planners.missions.splitting.split`, the
        scorer's times); that tour is kept where it flies the mission faster than the policy's
        own (``info["resplit"]``: how many rollouts it was for).
        """
        deadline = None if limit is None else watch.started + 0.95 * limit
        t0 = time.perf_counter()
        tour, extra = physics_rollout(model, field, deadline=deadline, threads=self.threads)
        t1 = time.perf_counter()
        descent = None if self.polish is None else TurnDescent.within(field, deadline)
        best, best_s, resplit, moves, order = self._finish(field, tour, deadline, descent)
        need = time.perf_counter() - t0
        more: dict[str, Any] = {"resplit": resplit, "descent_moves": moves}
        if deadline is None or extra["appended_after_deadline"] or not tour:
            return best, {**extra, "rollouts": 1, "best": "greedy", **more}
        label, rollouts = "greedy", 1
        rng = np.random.default_rng(seed)
        # the kicks come last, on the best order so far: the rollouts stop where they begin
        # (where there is an order to kick and it is long enough, else the rollouts go on)
        kicks = self.kick_share > 0 and order is not None and field.n_targets >= KICKABLE
        share = self.kick_share if kicks else 0.0
        kicks_from = deadline - share * max(deadline - time.perf_counter(), 0.0)
        # a sampled rollout and its descent take about what the greedy one and its descent did
        while time.perf_counter() + max(1.2 * (t1 - t0), need) <= kicks_from:
            t0 = time.perf_counter()
            cand, info = physics_rollout(
                model,
                field,
                deadline=deadline,
                threads=self.threads,
                rng=rng,
                temperature=SAMPLE_TEMPERATURE,
            )
            t1 = time.perf_counter()
            rollouts += 1
            if info["appended_after_deadline"] or not cand:
                break
            cand, value, again, moved, descended = self._finish(field, cand, deadline, descent)
            more["resplit"] += again
            more["descent_moves"] += moved
            need = time.perf_counter() - t0
            if value < best_s:
                best, best_s = cand, value
                order = order if descended is None else descended
                label = f"sampled (T={SAMPLE_TEMPERATURE}), rollout {rollouts}"
        if kicks and descent is not None and order is not None:
            best, best_s, more["kicks"], won = self._kick(
                field, descent, order, best, best_s, deadline, rng
            )
            label += ", kicked" if won else ""
        return best, {**extra, "rollouts": rollouts, "best": label, **more}

    def _kick(
        self,
        field: Field,
        descent: TurnDescent,
        order: np.ndarray,
        best: tuple[int, ...],
        best_s: float,
        deadline: float,
        rng: np.random.Generator,
    ) -> tuple[tuple[int, ...], float, dict[str, int], bool]:
        """Kicks out of ``order``'s local optimum until ``deadline``, in slices.

        The kicks judge a path by its flight time alone, and the sorties the split cuts can
        make a shorter path a longer mission: each slice's path, where a kick made it
        shorter, is cut and scored, and the best mission is kept. A slice lasts
        :data:`KICK_SLICE_SPLITS` splits (at least :data:`KICK_SLICE_S`), so the splits take
        about a tenth of the time. Returns the best tour, its mission time, the kicks' counts
        and whether a kicked path's tour is the best.
        """
        kick = TurnKicks(descent)
        limited = field.drone.limited
        # a mission ends with the flight home, which the descent does not see
        home_s = 0.5 * out_and_back_times_s(field, field.targets) if limited else None
        split_s = split_time_s(field, "time") if limited else 0.0
        slice_s = max(KICK_SLICE_SPLITS * split_s, KICK_SLICE_S)
        until = deadline - split_s
        tally, won = {"kicks": 0, "kept": 0, "scored": 0}, False
        while time.perf_counter() < until:
            kicked = kick(order, min(until, time.perf_counter() + slice_s), rng, home_s)
            tally["kicks"] += kicked.kicks
            tally["kept"] += kicked.kept
            if kicked.kicks == 0 and until - time.perf_counter() < 2 * FIRST_KICK_ROUND_S:
                break  # too near the deadline for another
            if not kicked.kept:
                continue
            order = kicked.order
            cand = self._cut(field, order, deadline)
            tally["scored"] += 1
            score = score_tour(field, cand) if cand else None
            if score is not None and score.valid and score.mission_time_s < best_s:
                best, best_s, won = cand, score.mission_time_s, True
        return best, best_s, tally, won

    def _finish(
        self,
        field: Field,
        tour: tuple[int, ...],
        deadline: float | None,
        descent: TurnDescent | None,
    ) -> tuple[tuple[int, ...], float, int, int, np.ndarray | None]:
        """A rollout's tour or one from its visiting order, descended and split, the faster.

        Returns the tour, its mission time, 1 where the order's tour won (else 0), the moves
        the descent applied and the descended order (target positions; ``None`` without a
        descent). With ``polish=None`` the rollout stands; without a descent (no time was left
        to build it) the order is only split.
        """
        own = score_tour(field, tour).mission_time_s if tour else float("inf")
        if self.polish is None or not tour:
            return tour, own, 0, 0, None
        order = [field.start, *(int(c) for c in tour[1:] if c != field.start)]
        if len(order) != field.n_targets:
            return tour, own, 0, 0, None
        split_s = split_time_s(field, "time") if field.drone.limited else 0.0
        until = None if deadline is None else deadline - split_s
        moves, descended = 0, None
        positions = field.target_position[np.asarray(order)]
        if descent is not None and (until is None or time.perf_counter() < until):
            found = descent(positions, deadline=until)
            descended, positions, moves = found.order, found.order, found.moves
        cand = self._cut(field, positions, deadline)
        if not cand:
            return tour, own, 0, moves, descended
        score = score_tour(field, cand)
        if score.valid and score.mission_time_s < own:
            return cand, score.mission_time_s, 1, moves, descended
        return tour, own, 0, moves, descended

    @staticmethod
    def _cut(field: Field, positions: np.ndarray, deadline: float | None) -> tuple[int, ...]:
        """The tour of an order (target positions, the start first).

        Cut into sorties by the exact split where the drone has limits; ``()`` where the split
        would not end by the deadline or no split fits the limits.
        """
        order = [int(c) for c in field.targets[positions]]
        if not field.drone.limited:
            return tuple(order)
        split_s = split_time_s(field, "time")
        if deadline is not None and time.perf_counter() + split_s > deadline:
            return ()
        try:
            return split(field, order, deadline=deadline)
        except ValueError:  # no split of this order fits the limits
            return ()

    def _plan_big(
        self,
        field: Field,
        seed: int | None,
        limit: float | None,
        watch: Stopwatch,
        polish: PathPolish | None = None,
    ) -> tuple[tuple[int, ...], dict[str, Any]]:
        """A field beyond the canvas: crop rollouts, the fastest kept (see :class:`RLPlanner`).

        Without a time limit, one greedy rollout on the ``crop`` crop. With one: greedy
        rollouts on the crops of :data:`BIG_CROPS` (``crop`` first), then rollouts that sample
        the policy (temperature :data:`SAMPLE_TEMPERATURE`, seeded) while the budget allows
        another; each complete rollout is descended by ``polish`` (when given) and the tours
        are ranked by :func:`agri_gym.costs.tour_time_s`, the objective (under the field's
        motion model).
        """
        deadline = None if limit is None else watch.started + 0.95 * limit
        reserve = 0.0 if polish is None or limit is None else polish_reserve_s(field, limit)
        t0 = time.perf_counter()
        tour, extra = crop_rollout(
            self.model,
            field,
            crop=self.crop,
            deadline=None if deadline is None else deadline - reserve,
            threads=self.threads,
        )
        label = f"greedy, crop {self.crop}"
        if deadline is None or extra["appended_after_deadline"]:
            return self._polish_one(field, tour, polish, deadline, {**extra, "best": label})
        per_cell_s = (time.perf_counter() - t0) / self.crop**2  # per crop cell, whole rollout
        raw_best_s = tour_time_s(field, tour)
        t1 = time.perf_counter()
        best, best_s = (tour, raw_best_s) if polish is None else polish(tour, deadline, raw_best_s)
        polish_s = time.perf_counter() - t1
        rng = np.random.default_rng(seed)
        queue = [c for c in BIG_CROPS if c != self.crop]
        rollouts = 1
        while True:
            crop, sampled = (queue.pop(0), False) if queue else (self.crop, True)
            need = per_cell_s * max(crop, 13) ** 2 + polish_s
            if time.perf_counter() + 1.2 * need > deadline:
                if sampled:
                    break
                continue  # another crop (or the sampling) may still fit
            cand, info = crop_rollout(
                self.model,
                field,
                crop=crop,
                deadline=deadline - polish_s,
                threads=self.threads,
                rng=rng if sampled else None,
                temperature=SAMPLE_TEMPERATURE,
            )
            rollouts += 1
            if info["appended_after_deadline"]:
                break  # cut short: not the policy's tour
            value = tour_time_s(field, cand)
            raw_best_s = min(raw_best_s, value)
            if polish is not None:
                t1 = time.perf_counter()
                cand, value = polish(cand, deadline, value)
                polish_s = time.perf_counter() - t1
            if value < best_s:
                best, best_s = cand, value
                kind = f"sampled (T={SAMPLE_TEMPERATURE})" if sampled else "greedy"
                label = f"{kind}, crop {crop}"
        more: dict[str, Any] = {**extra, "rollouts": rollouts, "best": label}
        if polish is not None:
            more["polish"] = polish.info(raw_best_s, best_s)
        return best, more

    @staticmethod
    def _polish_one(
        field: Field,
        tour: tuple[int, ...],
        polish: PathPolish | None,
        deadline: float | None,
        extra: dict[str, Any],
    ) -> tuple[tuple[int, ...], dict[str, Any]]:
        """One rollout's tour, polished when it is complete and a polish is given."""
        extra = {"rollouts": 1, **extra}
        if polish is None or len(tour) != field.n_targets:
            return tour, extra
        before = tour_time_s(field, tour)
        tour, after = polish(tour, deadline, before)
        return tour, {**extra, "polish": polish.info(before, after)}

    def _polisher(self, field: Field, seed: int | None) -> PathPolish | None:
        """The descent for ``field``'s rollouts (``None`` without a polish)."""
        return None if self.polish is None else PathPolish(field, 0 if seed is None else seed)

    def _plan_split(
        self, field: Field, seed: int | None, limit: float | None, watch: Stopwatch
    ) -> tuple[tuple[int, ...], dict[str, Any]]:
        """The canvas policy's open path with the limits lifted, split into sorties."""
        fits = field.rows <= self.canvas[0] and field.cols <= self.canvas[1]

        def plan_open(
            fld: Field, *, seed: int | None = None, time_limit_s: float | None = None
        ) -> PlanResult:
            clock = Stopwatch()
            polish = self._polisher(fld, seed)
            if fits:
                tour, complete, steps = rollout(self.model, fld, threads=self.threads)
                deadline = None if time_limit_s is None else clock.started + 0.95 * time_limit_s
                more: dict[str, Any] = {"steps": steps}
                tour, more = self._polish_one(fld, tour, polish, deadline, more)
            else:
                tour, more = self._plan_big(fld, seed, time_limit_s, clock, polish)
                complete = len(tour) == fld.n_targets
            return PlanResult(tour if complete else (), clock.wall_s, clock.wall_s, self.name,
                              {**more, "feasible": complete})  # fmt: skip

        left = None if limit is None else max(limit - watch.wall_s, 1e-3)
        result = route_first_split_second(plan_open, field, seed=seed, time_limit_s=left)
        return result.tour, {k: v for k, v in result.info.items() if k != "feasible"}

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Roll the policy out on ``field`` and return its tour."""
        watch = Stopwatch()
        if not isinstance(field, Field):
            raise ValueError(f"field must be an agri_gym.Field, got {type(field).__name__}")
        check_seed(seed)
        limit = check_time_limit(time_limit_s, None)
        fits = field.rows <= self.canvas[0] and field.cols <= self.canvas[1]
        extra: dict[str, Any] = {}
        model, metadata, weights = self._policy_for(field)
        observation = model_observation(model)
        mismatch = self.check_physics(field, metadata, weights)
        need_s = physics_rollout_estimate_s(field)
        too_slow = limit is not None and need_s > PHYSICS_SHARE * limit
        if observation == "physics" and too_slow and self.observation != "physics":
            # each physics step prices every target: a rollout is quadratic in the targets
            observation = model_observation(self.model)
            extra["fallback"] = (
                f"the physics policy's rollout (~{need_s:.1f} s for {field.n_targets} targets) "
                f"does not fit {PHYSICS_SHARE:.0%} of the {limit:g} s budget: the canvas "
                "policy's rollouts, ranked by the field's flight time"
                + (", split into sorties (planners.split)" if field.drone.limited else "")
            )
        with watch.solver():
            if observation == "physics":
                tour, extra = self._plan_physics(model, field, seed, limit, watch)
                complete, steps = bool(tour), int(extra["steps"])
            elif field.drone.limited:
                tour, more = self._plan_split(field, seed, limit, watch)
                extra.update(more)
                complete, steps = bool(tour), int(extra.get("steps", 0))
            elif fits:
                tour, complete, steps = rollout(self.model, field, threads=self.threads)
                deadline = None if limit is None else watch.started + 0.95 * limit
                tour, more = self._polish_one(
                    field, tour, self._polisher(field, seed), deadline, {}
                )
                extra.update({k: v for k, v in more.items() if k == "polish"})
            else:
                tour, more = self._plan_big(field, seed, limit, watch, self._polisher(field, seed))
                extra.update(more)
                complete, steps = len(tour) == field.n_targets, int(extra["steps"])
        info = {
            "feasible": complete,
            "steps": steps,
            "observation": "physics"
            if observation == "physics"
            else "canvas"
            if fits
            else f"egocentric {self.crop}x{self.crop} crop",
            "policy": {
                "weights": weights_label(weights),
                "observation": observation,
                "trained_physics": metadata["physics"],
                "physics_mismatch": mismatch,
            },
            **extra,
            "params": {
                "weights": weights_label(self.weights),
                "device": self.device,
                "torch_device": str(self.model.device),
                "threads": self.threads,
                "canvas": list(self.canvas),
                "crop": self.crop,
                "polish": self.polish,
                "deterministic": True,
                "trained_timesteps": self.metadata.get("timesteps"),
            },
        }
        return PlanResult(
            tour=tour if complete else (),
            wall_time_s=watch.wall_s,
            solver_time_s=watch.solver_s,
            planner=self.name,
            info=info,
        )
