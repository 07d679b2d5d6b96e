"""Rolling a policy out: in the env on its own canvas, or by crops on any bigger field.

On a field that fits the policy's canvas the policy steps the env (:func:`rollout`). On a
bigger one it sees an egocentric crop of the canvas observation around the UAV
(:func:`crop_rollout`): the fully convolutional network gives one logit per cell of any crop.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from agri_gym.costs import leg_travel_times_s
from agri_gym.env import AgriSprayEnv
from agri_gym.field import CellKind, Field
from planners.rl.policy import N_CHANNELS_OBS, check_fits, model_canvas, torch_threads

__all__ = [
    "BIG_CROPS",
    "CROP",
    "PHYSICS_SHARE",
    "PHYSICS_S_PER_STEP_TARGET",
    "SAMPLE_TEMPERATURE",
    "cell_logits",
    "check_crop",
    "crop_rollout",
    "physics_rollout",
    "physics_rollout_estimate_s",
    "pick_index",
    "rollout",
]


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
    canvas = model_canvas(model)
    check_fits(field, canvas)
    env = AgriSprayEnv(field, canvas=canvas)
    obs, _ = env.reset()
    steps = 0
    mask = env.action_masks()
    terminated = truncated = not mask.any()
    with torch_threads(threads):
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


def check_crop(crop: object) -> int:
    """A crop side: an odd integer >= 3."""
    if isinstance(crop, bool) or not isinstance(crop, int) or crop < 3 or crop % 2 == 0:
        raise ValueError(f"crop must be an odd int >= 3, got {crop!r}")
    return crop


def cell_logits(model: Any, obs: np.ndarray) -> np.ndarray:
    """The policy's per-cell logits on an observation of *any* ``(C, H, W)`` shape.

    ``C`` is the policy's: 6 (canvas) or 14 (physics).

    The same modules as :class:`CellPolicy`'s forward pass (stem, residual 3x3 blocks with the
    pooled in-field context, 1x1 head minus the nearest-first prior), applied fully
    convolutionally, so a policy trained on one canvas runs on another.
    """
    # torch is the optional rl extra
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


def pick_index(logits: np.ndarray, rng: np.random.Generator | None, temperature: float) -> int:
    """The arg-max of ``logits`` (``rng`` None), else a draw of their softmax at ``temperature``."""
    if rng is None:
        return int(np.argmax(logits))
    p = np.exp((logits - logits.max()) / temperature)
    return int(rng.choice(p.size, p=p / p.sum()))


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
    check_crop(crop)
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
    with torch_threads(threads):
        while left:
            if deadline is not None and time.perf_counter() > deadline:
                # nearest by straight line (cheap, so the deadline holds at any size)
                rest = _nearest_first(uncovered, cur)
                tour.extend(rest)
                appended += len(rest)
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
            legs = leg_travel_times_s(field, np.full(cand.size, cur), cand)
            diag = size * w * math.sqrt(2.0) / speed
            obs[5, rr + (r0 - r + h), cc + (c0 - c + h)] = np.minimum(legs / diag, 1.0)
            logits = cell_logits(model, obs)[rr + (r0 - r + h), cc + (c0 - c + h)]
            cur = int(cand[pick_index(logits, rng, temperature)])
            cr, ccol = divmod(cur, cols)
            uncovered[cr, ccol] = False
            covered[cr, ccol] = True
            tour.append(cur)
            left -= 1
            steps += 1
    return tuple(tour), {"steps": steps, "crops_grown": grown, "appended_after_deadline": appended}


#: Seconds per step and target of :func:`physics_rollout` (each step prices every target
#: under the field's physics, then one forward pass): measured 1.45 us on the loaded 2-core
#: machine on the parcel es-051 (2,851 targets, stop-and-turn; 4.1 ms a step), rounded up.
PHYSICS_S_PER_STEP_TARGET = 2e-6
#: The share of ``plan()``'s budget a physics rollout may be expected to take.
PHYSICS_SHARE = 0.8


def physics_rollout_estimate_s(field: Field) -> float:
    """Expected seconds of one :func:`physics_rollout` of ``field`` (a step per target)."""
    return PHYSICS_S_PER_STEP_TARGET * float(field.n_targets) ** 2


def physics_rollout(
    model: Any,
    field: Field,
    *,
    deadline: float | None = None,
    threads: int | None = None,
    rng: np.random.Generator | None = None,
    temperature: float = 1.0,
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """Roll a physics policy out in the env (``observation="physics"``) on a field of any size.

    The env flies the field's motion model and sorties (the station's cell is the action
    "return to the station", offered when it is not pointless); the policy's fully
    convolutional logits (:func:`cell_logits`) are taken on the env's canvas: the policy's own
    when the field fits it, else the field's. Arg-max over the masked logits, or sampled at
    ``temperature`` with ``rng``. If ``deadline`` (``time.perf_counter()``) passes, each step
    left takes the offered target with the least marginal time (the return when only it is
    offered), so the tour stays valid, and ``info["appended_after_deadline"]`` counts them.

    Returns:
        ``(tour, info)``: the tour (returns to the station included; ``()`` if the env ended
        without covering every target) and counts of the steps and the fallback steps.
    """
    canvas = model_canvas(model)
    if field.rows > canvas[0] or field.cols > canvas[1]:
        canvas = (field.rows, field.cols)
    env = AgriSprayEnv(field, canvas=canvas, observation="physics")
    obs, _ = env.reset()
    mask = env.action_masks()
    station = env.cell_to_action(field.start)
    steps = appended = 0
    terminated = not mask.any()
    with torch_threads(threads):
        while mask.any():
            cand = np.flatnonzero(mask)
            if deadline is not None and time.perf_counter() > deadline:
                targets = cand[cand != station]
                if targets.size:
                    action = int(targets[np.argmin(obs[5].ravel()[targets])])
                else:
                    action = station
                appended += 1
            else:
                logits = cell_logits(model, obs).ravel()[cand]
                action = int(cand[pick_index(logits, rng, temperature)])
            obs, _, terminated, truncated, _ = env.step(action)
            steps += 1
            mask = env.action_masks()
            if terminated or truncated:
                break
    tour = env.tour if terminated else ()
    return tour, {"steps": steps, "appended_after_deadline": appended}


def _nearest_first(uncovered: np.ndarray, cur: int) -> list[int]:
    """The ``uncovered`` cells from ``cur`` on, each the nearest left by straight line.

    Ties go to the lowest cell index. A step looks at the four neighbours, then the four
    diagonal ones (in index order), and only then searches the square rings around the UAV
    until one holds a cell (Chebyshev distance ``r``) and takes the nearest in the square of
    half-side ``ceil(r * sqrt(2))``, which holds every cell as near: an argmin over every cell
    left made 15,000 appends take 1.4 s.
    """
    left = uncovered.copy()
    rows, cols = left.shape
    free = bytearray(left.ravel().astype(np.uint8).tobytes())
    out: list[int] = []
    for _ in range(int(left.sum())):
        r, c = divmod(cur, cols)
        nxt = -1
        for dr, dc in _NEIGHBOURS:
            rr, cc = r + dr, c + dc
            if 0 <= rr < rows and 0 <= cc < cols and free[rr * cols + cc]:
                nxt = rr * cols + cc
                break
        if nxt < 0:
            ring = 2
            while not left[max(r - ring, 0) : r + ring + 1, max(c - ring, 0) : c + ring + 1].any():
                ring += 1
            reach = math.ceil(ring * math.sqrt(2.0))
            r0, c0 = max(r - reach, 0), max(c - reach, 0)
            rr_, cc_ = np.nonzero(left[r0 : r + reach + 1, c0 : c + reach + 1])
            rr_, cc_ = rr_ + r0, cc_ + c0
            d = (rr_ - r) ** 2 + (cc_ - c) ** 2
            near = d == d.min()
            nxt = int(np.min(rr_[near] * cols + cc_[near]))
        cur = nxt
        left[divmod(cur, cols)] = False
        free[cur] = 0
        out.append(cur)
    return out


#: The neighbours at distance 1, then sqrt(2), each group in cell-index order.
_NEIGHBOURS = ((-1, 0), (0, -1), (0, 1), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1))
