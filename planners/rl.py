"""RL planner: a MaskablePPO policy (sb3-contrib) rolled out in the AgriSpray env.

One policy serves every field that fits its canvas: it was trained on
``AgriSprayRandom-v0``-style random fields (rectangles and irregular fields, 3x3 .. 8x8) by
``scripts/train_rl.py``, which ships the weights in ``planners/weights/``.

The network is fully convolutional so that what it learns about one neighbourhood of the
field applies everywhere on the canvas: a residual 3x3 conv trunk (with a pooled field-wide
context added half-way, because a 3x3 stack alone cannot see across an 8x8 field) and a 1x1
conv that gives one logit per canvas cell, i.e. per action, minus a learned multiple of the
leg-time observation channel (a nearest-first prior, so training starts from a soft greedy
policy and learns where to deviate from it). The critic pools the same trunk.

torch and stable-baselines3 are imported lazily (inside functions), so ``import planners``
stays fast; the network classes are built on first use by :func:`policy_class`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from agri_gym.field import CellKind, Field
from planners.base import PlanResult, Stopwatch, check_seed, check_time_limit

__all__ = [
    "DEFAULT_WEIGHTS",
    "RETRAIN_HINT",
    "RLPlanner",
    "load_model",
    "policy_class",
    "rollout",
]

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: The shipped policy (made by ``python scripts/train_rl.py --retrain``).
DEFAULT_WEIGHTS = WEIGHTS_DIR / "agrispray_maskppo.zip"
RETRAIN_HINT = "python scripts/train_rl.py --retrain"
#: The canvas observation's channels (agri_gym.observe.CHANNELS).
N_CHANNELS_OBS = 6


@lru_cache(maxsize=1)
def policy_class() -> type:
    """The ``CellPolicy`` class (a MaskableActorCriticPolicy with per-cell logits).

    Built lazily so torch/sb3 load only when an RL model is used; cached so that every caller
    (and pickled references inside a saved model) sees the same class object.
    """
    return _build_classes()["CellPolicy"]


def _build_classes() -> dict[str, type]:
    import torch as th
    from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
    from torch import nn

    class CellTrunk(BaseFeaturesExtractor):  # type: ignore[misc]
        """Residual 3x3 conv trunk over the (6, H, W) observation, flattened per cell."""

        def __init__(self, observation_space: Any, channels: int = 32, blocks: int = 4) -> None:
            n_in, height, width = (int(v) for v in observation_space.shape)
            # one extra plane: the raw leg-time channel, passed through for the heads' prior
            super().__init__(observation_space, features_dim=(channels + 1) * height * width)
            self.channels, self.height, self.width = channels, height, width
            self.stem = nn.Conv2d(n_in, channels, 3, padding=1)
            self.blocks = nn.ModuleList(
                nn.Conv2d(channels, channels, 3, padding=1) for _ in range(blocks)
            )
            self.context = nn.Linear(channels, channels)
            self.context_at = blocks // 2

        def forward(self, obs: th.Tensor) -> th.Tensor:
            in_field = obs[:, 4:5]
            cells = in_field.sum(dim=(2, 3)).clamp(min=1.0)
            x = th.relu(self.stem(obs))
            for k, conv in enumerate(self.blocks):
                if k == self.context_at:
                    pooled = (x * in_field).sum(dim=(2, 3)) / cells
                    x = x + th.relu(self.context(pooled))[:, :, None, None]
                x = x + th.relu(conv(x))
            return th.flatten(th.cat([x, obs[:, 5:6]], dim=1), 1)

    class CellHeads(nn.Module):
        """Per-cell action logits (1x1 conv plus a nearest-first prior) and a critic latent.

        The prior ``-nearness * leg_time`` makes the untrained policy a soft nearest
        neighbour, so PPO spends its steps learning where to deviate from greedy (tie-breaks,
        not stranding cells) instead of rediscovering that short legs are cheap. ``nearness``
        is learned (its softplus keeps it positive).
        """

        def __init__(
            self, channels: int, height: int, width: int, value_dim: int = 64, prior: float = 30.0
        ) -> None:
            super().__init__()
            self.shape = (channels + 1, height, width)
            self.latent_dim_pi = height * width
            self.latent_dim_vf = value_dim
            self.logits = nn.Conv2d(channels, 1, 1)
            # inverse softplus, so that softplus(raw) == prior at the start
            self.nearness_raw = nn.Parameter(th.tensor(float(prior + np.log1p(-np.exp(-prior)))))
            self.value = nn.Sequential(nn.Linear(2 * channels, value_dim), nn.ReLU())

        def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
            return self.forward_actor(features), self.forward_critic(features)

        def forward_actor(self, features: th.Tensor) -> th.Tensor:
            x = features.view(-1, *self.shape)
            prior = nn.functional.softplus(self.nearness_raw) * x[:, -1:]
            return th.flatten(self.logits(x[:, :-1]) - prior, 1)

        def forward_critic(self, features: th.Tensor) -> th.Tensor:
            x = features.view(-1, *self.shape)[:, :-1]
            pooled = th.cat([x.mean(dim=(2, 3)), x.amax(dim=(2, 3))], dim=1)
            return self.value(pooled)

    class CellPolicy(MaskableActorCriticPolicy):  # type: ignore[misc]
        """MaskablePPO policy whose logits come straight from the per-cell head."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            kwargs.setdefault("features_extractor_class", CellTrunk)
            super().__init__(*args, **kwargs)

        def _build_mlp_extractor(self) -> None:
            trunk: Any = self.features_extractor
            heads: Any = CellHeads(trunk.channels, trunk.height, trunk.width)
            self.mlp_extractor = heads

        def _build(self, lr_schedule: Any) -> None:
            super()._build(lr_schedule)
            # The head already emits one logit per action: a dense H*W x H*W layer on top would
            # tie every cell to absolute canvas positions and lose the conv's translation sharing.
            self.action_net = nn.Identity()
            heads: Any = self.mlp_extractor
            nn.init.orthogonal_(heads.logits.weight, gain=0.01)
            nn.init.zeros_(heads.logits.bias)
            optimizer_class: Any = self.optimizer_class
            self.optimizer = optimizer_class(
                self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
            )

    # Picklable by reference: a saved model names planners.rl.CellPolicy etc.
    for cls in (CellTrunk, CellHeads, CellPolicy):
        cls.__module__ = __name__
        cls.__qualname__ = cls.__name__
        globals()[cls.__name__] = cls
    return {"CellTrunk": CellTrunk, "CellHeads": CellHeads, "CellPolicy": CellPolicy}


def __getattr__(name: str) -> Any:
    # Unpickling a saved model looks up planners.rl.CellPolicy (and friends) by name.
    if name in ("CellTrunk", "CellHeads", "CellPolicy"):
        policy_class()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _check_device(device: object) -> str:
    if not isinstance(device, str) or not (
        device in ("auto", "cpu", "cuda") or device.startswith("cuda:")
    ):
        raise ValueError(f"device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    return device


def _weights_path(weights: object) -> Path:
    if weights is None:
        return DEFAULT_WEIGHTS
    if not isinstance(weights, (str, Path)):
        raise ValueError(f"weights must be None or a path to a .zip, got {weights!r}")
    return Path(weights)


def load_model(weights: str | Path | None = None, device: str = "auto") -> Any:
    """Load a trained MaskablePPO model (the shipped one by default).

    Raises:
        ValueError: the weights file does not exist (with the command that regenerates it).
    """
    path = _weights_path(weights)
    device = _check_device(device)
    if not path.is_file():
        raise ValueError(
            f"RL weights file {str(path)!r} not found; regenerate the shipped policy with "
            f"`{RETRAIN_HINT}` (or pass weights= a model saved by scripts/train_rl.py)"
        )
    policy_class()  # define the classes the saved model refers to
    import zipfile

    from sb3_contrib import MaskablePPO

    try:
        return MaskablePPO.load(str(path), device=device)
    except (zipfile.BadZipFile, KeyError, EOFError, ValueError) as exc:
        raise ValueError(
            f"RL weights file {str(path)!r} is not a model saved by scripts/train_rl.py "
            f"({type(exc).__name__}: {exc}); regenerate it with `{RETRAIN_HINT}`"
        ) from exc


def model_canvas(model: Any) -> tuple[int, int]:
    """The (rows, cols) canvas a model was trained on, from its observation space."""
    _, height, width = (int(v) for v in model.observation_space.shape)
    return height, width


def check_fits(field: Field, canvas: tuple[int, int]) -> None:
    """Raise a ValueError when ``field`` is larger than the policy's canvas."""
    if field.rows > canvas[0] or field.cols > canvas[1]:
        raise ValueError(
            f"field {field.rows}x{field.cols} is larger than the RL policy's "
            f"{canvas[0]}x{canvas[1]} canvas; retrain for a larger canvas with "
            f"`python scripts/train_rl.py --retrain --canvas {max(field.rows, canvas[0])}x"
            f"{max(field.cols, canvas[1])}`"
        )


@contextmanager
def _torch_threads(threads: int | None) -> Iterator[None]:
    """Run the block with ``threads`` intra-op torch threads, restoring the count after."""
    if threads is None:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def rollout(
    model: Any, field: Field, *, threads: int | None = None
) -> tuple[tuple[int, ...], bool, int]:
    """Roll the policy out greedily (deterministic, masked) on ``field``.

    Args:
        model: a MaskablePPO model (see :func:`load_model`).
        field: the field to cover; it must fit the model's canvas.
        threads: torch CPU threads during the rollout (``None`` leaves torch's setting).

    Returns:
        (tour, complete, steps): the visited cells start first, whether every target was
        covered, and the number of policy steps taken.
    """
    from agri_gym.env import AgriSprayEnv

    canvas = model_canvas(model)
    check_fits(field, canvas)
    env = AgriSprayEnv(field, canvas=canvas)
    obs, _ = env.reset()
    steps = 0
    mask = env.action_masks()
    terminated = truncated = not mask.any()
    with _torch_threads(threads):
        while not (terminated or truncated):
            action, _ = model.predict(obs, deterministic=True, action_masks=mask)
            obs, _, terminated, truncated, _ = env.step(int(np.asarray(action).item()))
            mask = env.action_masks()
            steps += 1
    return env.tour, bool(not mask.any()), steps


#: Side of the egocentric crop a policy sees on a field larger than its canvas (odd).
CROP = 17
#: Crops of the greedy rollouts on a big field with a time limit, in order (then sampling).
BIG_CROPS = (17, 25, 13, 41)
#: Softmax temperature of the sampled rollouts (on the policy's logits).
SAMPLE_TEMPERATURE = 0.5


def _check_crop(crop: object) -> int:
    if isinstance(crop, bool) or not isinstance(crop, int) or crop < 3 or crop % 2 == 0:
        raise ValueError(f"crop must be an odd int >= 3, got {crop!r}")
    return crop


def cell_logits(model: Any, obs: np.ndarray) -> np.ndarray:
    """The policy's per-cell logits on an observation of *any* ``(6, H, W)`` shape.

    The same modules as :class:`CellPolicy`'s forward pass (stem, residual 3x3 blocks with the
    pooled in-field context, 1x1 head minus the nearest-first prior), applied fully
    convolutionally, so a policy trained on one canvas runs on another.
    """
    import torch as th
    from torch import nn

    policy = model.policy
    trunk, heads = policy.features_extractor, policy.mlp_extractor
    with th.no_grad():
        x_in = th.as_tensor(obs[None], dtype=th.float32, device=policy.device)
        in_field = x_in[:, 4:5]
        cells = in_field.sum(dim=(2, 3)).clamp(min=1.0)
        x = th.relu(trunk.stem(x_in))
        for k, conv in enumerate(trunk.blocks):
            if k == trunk.context_at:
                pooled = (x * in_field).sum(dim=(2, 3)) / cells
                x = x + th.relu(trunk.context(pooled))[:, :, None, None]
            x = x + th.relu(conv(x))
        prior = nn.functional.softplus(heads.nearness_raw) * x_in[:, 5:6]
        logits = heads.logits(x) - prior
    return np.asarray(logits[0, 0].cpu().numpy(), dtype=np.float64)


def crop_rollout(
    model: Any,
    field: Field,
    *,
    crop: int = CROP,
    deadline: float | None = None,
    threads: int | None = None,
    rng: np.random.Generator | None = None,
    temperature: float = 1.0,
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """Roll the policy out on a field of any size, seeing an egocentric crop of it.

    Each step the policy gets the canvas observation of the ``crop x crop`` cells centred on
    the UAV, as if that crop were its field (cells beyond the field are canvas padding; leg
    times are divided by the time to fly the crop's diagonal), and picks among the uncovered
    targets in it by its logits (:func:`cell_logits`). When the crop holds no uncovered
    target it grows (``2 k + 1``) until it does. If ``deadline`` (``time.perf_counter()``)
    passes, the targets left are appended nearest first (by straight line), and ``info`` counts
    them.

    Returns:
        ``(tour, info)``: the tour (start first, every target once) and counts of the steps,
        the crops grown and the targets appended after the deadline.
    """
    import time

    _check_crop(crop)
    rows, cols, w = field.rows, field.cols, field.cell_width_m
    speed = field.drone.speed_mps
    kinds = np.asarray(field.kind_grid)
    uncovered = kinds == CellKind.TARGET
    cur = int(field.start)
    uncovered[divmod(cur, cols)] = False
    covered = np.zeros_like(uncovered)
    covered[divmod(cur, cols)] = True
    nofly = (kinds == CellKind.NOFLY).astype(np.float32)
    left = int(uncovered.sum())
    tour = [cur]
    steps = grown = appended = 0
    with _torch_threads(threads):
        while left:
            if deadline is not None and time.perf_counter() > deadline:
                # nearest by straight line (cheap, so the deadline holds at any size)
                rest = np.flatnonzero(uncovered.ravel())
                rr, rc = np.divmod(rest, cols)
                while rest.size:
                    cr, ccol = divmod(cur, cols)
                    k = int(np.argmin((rr - cr) ** 2 + (rc - ccol) ** 2))
                    cur = int(rest[k])
                    tour.append(cur)
                    rest, rr, rc = np.delete(rest, k), np.delete(rr, k), np.delete(rc, k)
                    appended += 1
                break
            r, c = divmod(cur, cols)
            size = crop
            while True:
                h = size // 2
                r0, r1, c0, c1 = (
                    max(r - h, 0),
                    min(r + h + 1, rows),
                    max(c - h, 0),
                    min(c + h + 1, cols),
                )
                if uncovered[r0:r1, c0:c1].any() or size > 2 * max(rows, cols):
                    break
                size = 2 * size + 1
                grown += 1
            obs = np.zeros((N_CHANNELS_OBS, size, size), dtype=np.float32)
            sr, sc = slice(r0 - r + h, r1 - r + h), slice(c0 - c + h, c1 - c + h)
            obs[0, sr, sc] = uncovered[r0:r1, c0:c1]
            obs[1, sr, sc] = covered[r0:r1, c0:c1]
            obs[2, h, h] = 1.0
            obs[3, sr, sc] = nofly[r0:r1, c0:c1]
            obs[4, sr, sc] = 1.0
            rr, cc = np.nonzero(uncovered[r0:r1, c0:c1])
            cand = (rr + r0) * cols + (cc + c0)
            legs = field.leg_distances_m(np.full(cand.size, cur), cand) / speed
            diag = size * w * math.sqrt(2.0) / speed
            obs[5, rr + (r0 - r + h), cc + (c0 - c + h)] = np.minimum(legs / diag, 1.0)
            logits = cell_logits(model, obs)[rr + (r0 - r + h), cc + (c0 - c + h)]
            if rng is None:
                pick = int(np.argmax(logits))
            else:
                z = (logits - logits.max()) / temperature
                p = np.exp(z)
                pick = int(rng.choice(p.size, p=p / p.sum()))
            cur = int(cand[pick])
            cr, ccol = divmod(cur, cols)
            uncovered[cr, ccol] = False
            covered[cr, ccol] = True
            tour.append(cur)
            left -= 1
            steps += 1
    return tuple(tour), {"steps": steps, "crops_grown": grown, "appended_after_deadline": appended}


class RLPlanner:
    """Plan a tour with the trained MaskablePPO policy.

    Args:
        weights: path to a model saved by ``scripts/train_rl.py``; ``None`` loads the shipped
            ``planners/weights/agrispray_maskppo.zip``.
        device: torch device, ``"auto"`` (CUDA when present), ``"cpu"``, ``"cuda"``, ``"cuda:N"``.
        threads: torch CPU threads during a rollout. 1 by default: a rollout is one batch-1
            forward pass of an 8x8 conv net per step, where extra threads only add
            synchronisation (measured here: 0.1 s vs 2.8 s per 8x8 rollout with 2 threads on
            busy shared cores). ``None`` leaves torch's own setting.

        crop: on a field larger than the policy's canvas, the side of the egocentric crop the
            policy sees each step (:func:`crop_rollout`; 17 by default).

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
    ) -> None:
        self.weights = _weights_path(weights)
        self.device = _check_device(device)
        if threads is not None and (
            isinstance(threads, bool) or not isinstance(threads, int) or threads <= 0
        ):
            raise ValueError(f"threads must be None or a positive int, got {threads!r}")
        self.threads = threads
        self.crop = _check_crop(crop)
        self.model = load_model(self.weights, self.device)
        self.canvas = model_canvas(self.model)
        meta_path = self.weights.with_suffix(".json")
        self.metadata: dict[str, Any] = (
            json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        )

    def _plan_big(
        self, field: Field, seed: int | None, limit: float | None, watch: Stopwatch
    ) -> tuple[tuple[int, ...], dict[str, Any]]:
        """A field beyond the canvas: crop rollouts, the fastest kept (see :class:`RLPlanner`).

        Without a time limit, one greedy rollout on the ``crop`` crop. With one: greedy
        rollouts on the crops of :data:`BIG_CROPS` (``crop`` first), then rollouts that sample
        the policy (temperature :data:`SAMPLE_TEMPERATURE`, seeded) while the budget allows
        another; the policy's tours are ranked by :func:`agri_gym.motion.tour_time_s`, the
        objective (under the field's motion model).
        """
        import time

        from agri_gym.motion import tour_time_s

        deadline = None if limit is None else watch.started + 0.95 * limit
        t0 = time.perf_counter()
        tour, extra = crop_rollout(
            self.model, field, crop=self.crop, deadline=deadline, threads=self.threads
        )
        if deadline is None or extra["appended_after_deadline"]:
            return tour, {**extra, "rollouts": 1, "best": f"greedy, crop {self.crop}"}
        per_cell_s = (time.perf_counter() - t0) / self.crop**2  # per crop cell, whole rollout
        best, best_s, label = tour, tour_time_s(field, tour), f"greedy, crop {self.crop}"
        rng = np.random.default_rng(seed)
        queue = [c for c in BIG_CROPS if c != self.crop]
        rollouts = 1
        while True:
            crop, sampled = (queue.pop(0), False) if queue else (self.crop, True)
            need = per_cell_s * max(crop, 13) ** 2
            if time.perf_counter() + 1.2 * need > deadline:
                if sampled:
                    break
                continue  # another crop (or the sampling) may still fit
            cand, info = crop_rollout(
                self.model,
                field,
                crop=crop,
                deadline=deadline,
                threads=self.threads,
                rng=rng if sampled else None,
                temperature=SAMPLE_TEMPERATURE,
            )
            rollouts += 1
            if info["appended_after_deadline"]:
                break  # cut short: not the policy's tour
            value = tour_time_s(field, cand)
            if value < best_s:
                best, best_s = cand, value
                kind = f"sampled (T={SAMPLE_TEMPERATURE})" if sampled else "greedy"
                label = f"{kind}, crop {crop}"
        return best, {**extra, "rollouts": rollouts, "best": label}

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
        with watch.solver():
            if fits:
                tour, complete, steps = rollout(self.model, field, threads=self.threads)
            else:
                tour, extra = self._plan_big(field, seed, limit, watch)
                complete, steps = len(tour) == field.n_targets, int(extra["steps"])
        info = {
            "feasible": complete,
            "steps": steps,
            "observation": "canvas" if fits else f"egocentric {self.crop}x{self.crop} crop",
            **extra,
            "params": {
                "weights": str(self.weights),
                "device": self.device,
                "torch_device": str(self.model.device),
                "threads": self.threads,
                "canvas": list(self.canvas),
                "crop": self.crop,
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
