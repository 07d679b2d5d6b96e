"""The RL policy's network and weights: building the classes, loading a saved model.

The network is fully convolutional so that what it learns about one neighbourhood of the
field applies everywhere on the canvas: a residual 3x3 conv trunk (with a pooled field-wide
context added half-way, because a 3x3 stack alone cannot see across an 8x8 field) and a 1x1
conv that gives one logit per canvas cell, i.e. per action, minus a learned multiple of the
leg-time observation channel (a nearest-first prior, so training starts from a soft greedy
policy and learns where to deviate from it). The critic pools the same trunk.

torch and stable-baselines3 are imported inside the functions that need them, so
``import planners`` stays fast; the network classes are built on first use by
:func:`policy_class`.
"""

from __future__ import annotations

import collections
import json
import pickle
import re
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from agri_gym.field import Field

__all__ = [
    "DEFAULT_WEIGHTS",
    "LOAD_ERRORS",
    "N_CHANNELS_OBS",
    "N_PHYSICS_OBS",
    "PHYSICS_WEIGHTS",
    "PICKLED_ENTRIES",
    "PICKLE_MODULE",
    "POLICY_CLASSES",
    "RETRAIN_HINT",
    "WEIGHTS_DIR",
    "WEIGHTS_FORMAT",
    "check_device",
    "check_fits",
    "check_metadata",
    "load_model",
    "model_canvas",
    "model_observation",
    "policy_class",
    "safe_objects",
    "torch_threads",
    "warm_start",
    "weights_label",
    "weights_path",
]

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: The shipped policy (made by ``python scripts/train_rl.py --retrain``).
DEFAULT_WEIGHTS = WEIGHTS_DIR / "agrispray_maskppo.zip"
#: The shipped physics policy (issue 24), used for stop-and-turn fields and sorties.
PHYSICS_WEIGHTS = WEIGHTS_DIR / "agrispray_physics.zip"
RETRAIN_HINT = "python scripts/train_rl.py --retrain"
#: The canvas observation's channels (agri_gym.env.observe.CHANNELS).
N_CHANNELS_OBS = 6
#: The physics observation's channels (agri_gym.env.observe.PHYSICS_CHANNELS).
N_PHYSICS_OBS = 14
#: The weights' metadata format this package reads (``"format"`` in the JSON beside a model;
#: a file without one is format 1, the canvas policy trained under the paper's model).
WEIGHTS_FORMAT = 2
#: The module a saved model names its classes by (the shipped weights say ``planners.rl``).
PICKLE_MODULE = "planners.rl"
#: The network classes once built (name -> class), for :mod:`planners.rl`'s ``__getattr__``.
POLICY_CLASSES: dict[str, type] = {}


@lru_cache(maxsize=1)
def policy_class() -> type:
    """The ``CellPolicy`` class (a MaskableActorCriticPolicy with per-cell logits).

    Built lazily so torch/sb3 load only when an RL model is used; cached so that every caller
    (and pickled references inside a saved model) sees the same class object.
    """
    return _build_classes()["CellPolicy"]


def _build_classes() -> dict[str, type]:
    # torch and sb3 are the optional rl extra (seconds to load)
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

    # Picklable by reference: a saved model names planners.rl.CellPolicy etc. (the package
    # resolves those names through its __getattr__, from this cache)
    for cls in (CellTrunk, CellHeads, CellPolicy):
        cls.__module__ = PICKLE_MODULE
        cls.__qualname__ = cls.__name__
        POLICY_CLASSES[cls.__name__] = cls
    return {"CellTrunk": CellTrunk, "CellHeads": CellHeads, "CellPolicy": CellPolicy}


def check_device(device: object) -> str:
    """A torch device name: ``auto``, ``cpu``, ``cuda`` or ``cuda:N``."""
    if not isinstance(device, str) or not (
        device in ("auto", "cpu", "cuda") or device.startswith("cuda:")
    ):
        raise ValueError(f"device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    return device


def weights_path(weights: object) -> Path:
    """The weights file: the shipped one for None, else the given path."""
    if weights is None:
        return DEFAULT_WEIGHTS
    if not isinstance(weights, (str, Path)):
        raise ValueError(f"weights must be None or a path to a .zip, got {weights!r}")
    return Path(weights)


def weights_label(path: Path) -> str:
    """How ``info`` names a weights file: ``planners/rl/weights/...`` when shipped.

    So that no machine's path lands in a benchmark row.
    """
    try:
        return str(path.resolve().relative_to(WEIGHTS_DIR.parents[2]))
    except ValueError:
        return str(path)


#: The pickled entries a saved MaskablePPO holds in its ``data`` (cloudpickle, base64), each
#: rebuilt by :func:`safe_objects` from the plain JSON beside it instead of being unpickled.
PICKLED_ENTRIES = (
    "policy_class",
    "observation_space",
    "action_space",
    "lr_schedule",
    "clip_range",
    "clip_range_vf",
    "rollout_buffer_class",
    "_last_obs",
    "_last_episode_starts",
    "_last_original_obs",
    "ep_info_buffer",
    "ep_success_buffer",
)


def _entry_json(item: dict[str, Any], key: str, path: Path) -> Any:
    """A plain attribute stored beside a pickled entry (a space's ``_shape``, ``n``)."""
    try:
        value = item[key]
        return json.loads(value) if isinstance(value, str) else value
    except (KeyError, TypeError, ValueError):
        raise ValueError(
            f"RL weights file {str(path)!r}: its {key!r} entry is not that of a model saved by "
            f"scripts/train_rl.py; regenerate it with `{RETRAIN_HINT}`"
        ) from None


def safe_objects(data: dict[str, Any], path: Path) -> dict[str, Any]:
    """Replacements for every pickled entry of a saved model's ``data``: nothing is unpickled.

    stable-baselines3 stores the policy class, the spaces and the schedules with cloudpickle,
    and unpickling runs whatever code the file names. Each entry is rebuilt instead from what
    the file says in plain JSON (the spaces' shape, dtype and size) and from this package's
    own classes; an entry not in :data:`PICKLED_ENTRIES` is refused, unread.

    Raises:
        ValueError: a pickled entry this package does not know, or a model that is not a
            ``planners.rl`` policy over ``(6, H, W)`` canvas observations.
    """
    # gymnasium comes with the rl extra's stable-baselines3
    from gymnasium import spaces

    pickled = sorted(k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v)
    unknown = [k for k in pickled if k not in PICKLED_ENTRIES]
    if unknown:
        raise ValueError(
            f"RL weights file {str(path)!r} holds pickled object(s) {unknown} that loading "
            "would have to execute; refused (a model saved by scripts/train_rl.py has none)"
        )
    entries = {k: v if isinstance(v, dict) else {} for k, v in data.items()}
    module = entries.get("policy_class", {}).get("__module__")
    if module != PICKLE_MODULE:
        raise ValueError(
            f"RL weights file {str(path)!r} is a policy of {module!r}, not {PICKLE_MODULE!r}: "
            f"not a model saved by scripts/train_rl.py; regenerate it with `{RETRAIN_HINT}`"
        )
    obs, act = entries.get("observation_space", {}), entries.get("action_space", {})
    shape = _entry_json(obs, "_shape", path)
    n_actions = _entry_json(act, "n", path)
    if (
        not isinstance(shape, list)
        or len(shape) != 3
        or shape[0] not in (N_CHANNELS_OBS, N_PHYSICS_OBS)
        or obs.get("dtype") != "float32"
        or not all(isinstance(v, int) and v > 0 for v in shape)
        or n_actions != shape[1] * shape[2]
    ):
        raise ValueError(
            f"RL weights file {str(path)!r}: observations {shape} / {n_actions} actions are not "
            f"the canvas ({N_CHANNELS_OBS}, H, W) or physics ({N_PHYSICS_OBS}, H, W) policy's / "
            f"H*W; regenerate it with "
            f"`{RETRAIN_HINT}`"
        )

    def constant(key: str, default: float | None) -> float | None:
        text = str(entries.get(key, {}).get("value_schedule", ""))
        found = re.fullmatch(r"ConstantSchedule\(val=([0-9.eE+-]+)\)", text)
        return float(found.group(1)) if found else default

    out: dict[str, Any] = {
        "policy_class": policy_class(),
        "observation_space": spaces.Box(
            -1.0 if shape[0] == N_PHYSICS_OBS else 0.0, 1.0, shape=tuple(shape), dtype=np.float32
        ),
        "action_space": spaces.Discrete(int(n_actions)),
        # rebuilt from the plain learning_rate by stable-baselines3's _setup_model
        "lr_schedule": None,
        "clip_range": constant("clip_range", 0.2),
        "clip_range_vf": constant("clip_range_vf", None),
        "rollout_buffer_class": None,  # MaskablePPO picks its own
        "_last_obs": None,
        "_last_episode_starts": None,
        "_last_original_obs": None,
        "ep_info_buffer": collections.deque(maxlen=100),
        "ep_success_buffer": collections.deque(maxlen=100),
    }
    return {k: out[k] for k in pickled}


#: What a corrupt, truncated or foreign weights file raises inside the loaders (zip, JSON,
#: torch's weights-only unpickler, stable-baselines3's checks).
LOAD_ERRORS = (
    zipfile.BadZipFile,
    zlib.error,
    KeyError,
    EOFError,
    ValueError,
    TypeError,
    RuntimeError,
    AssertionError,
    OSError,
    pickle.UnpicklingError,
)


def load_model(weights: str | Path | None = None, device: str = "auto") -> Any:
    """Load a trained MaskablePPO model (the shipped one by default), running no pickled code.

    The model's pickled entries are rebuilt (:func:`safe_objects`) and its tensors are read
    by stable-baselines3 with ``torch.load(..., weights_only=True)``, which refuses any pickle
    that names something other than tensors and plain containers.

    Raises:
        ValueError: the weights file does not exist (with the command that regenerates it), is
            corrupt or truncated, holds a pickled object that loading would execute, or is not
            a model saved by ``scripts/train_rl.py``.
    """
    path = weights_path(weights)
    device = check_device(device)
    if not path.is_file():
        raise ValueError(
            f"RL weights file {str(path)!r} not found; regenerate the shipped policy with "
            f"`{RETRAIN_HINT}` (or pass weights= a model saved by scripts/train_rl.py)"
        )
    policy_class()  # define the classes the saved model refers to
    # sb3-contrib is the optional rl extra
    from sb3_contrib import MaskablePPO

    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data").decode())
    except LOAD_ERRORS as exc:
        raise _not_a_model(path, exc) from exc
    if not isinstance(data, dict):
        raise _not_a_model(path, TypeError("its data entry is not a JSON object"))
    custom = safe_objects(data, path)
    kwargs = data.get("policy_kwargs")
    if isinstance(kwargs, dict) and ":serialized:" not in kwargs:
        # the saved tensors replace every weight: skip SB3's orthogonal initialisation first
        # (1.5 s of QR decompositions inside a plan() that loads the shipped policy)
        custom["policy_kwargs"] = {**kwargs, "ortho_init": False}
    try:
        return MaskablePPO.load(str(path), device=device, custom_objects=custom)
    except LOAD_ERRORS as exc:
        raise _not_a_model(path, exc) from exc


def _not_a_model(path: Path, exc: BaseException) -> ValueError:
    first = str(exc).splitlines()[0] if str(exc) else ""
    return ValueError(
        f"RL weights file {str(path)!r} is not a model saved by scripts/train_rl.py "
        f"({type(exc).__name__}: {first}); regenerate it with `{RETRAIN_HINT}`"
    )


def model_observation(model: Any) -> str:
    """``"physics"`` or ``"canvas"``: the env observation a model was trained on."""
    return "physics" if int(model.observation_space.shape[0]) == N_PHYSICS_OBS else "canvas"


def check_metadata(meta: Any, path: Path) -> dict[str, Any]:
    """The weights' metadata, checked: a format this package reads, with its training physics.

    A file without ``"format"`` is format 1 (the canvas policy of issue 9, trained under the
    paper's constant speed without sorties); its ``"physics"`` is filled in so.

    Raises:
        ValueError: the metadata is not a JSON object, or of another format (naming both).
    """
    if not isinstance(meta, dict):
        raise ValueError(f"RL weights metadata {str(path)!r} is not a JSON object")
    fmt = meta.get("format", 1)
    if isinstance(fmt, bool) or not isinstance(fmt, int) or not 1 <= fmt <= WEIGHTS_FORMAT:
        raise ValueError(
            f"RL weights {str(path)!r} are of weights format {fmt!r}, made by another version "
            f"of planners.rl; this version reads formats 1 to {WEIGHTS_FORMAT}: retrain with "
            f"`{RETRAIN_HINT}` or use the planners.rl that made them"
        )
    physics = meta.get("physics") or {"motion": ["paper"], "sorties": False, "energy": False}
    return {**meta, "format": fmt, "physics": physics}


def warm_start(model: Any, source: Any) -> None:
    """Copy a canvas policy's weights into a physics policy of the same network.

    Every parameter of the same shape is copied; the stem's weights on the physics
    observation's extra channels start at zero, so the physics policy begins as the canvas one
    with the turn-aware marginal time (channel 5) as its nearest-first prior.

    Raises:
        ValueError: the two networks differ in more than the stem's input channels.
    """
    # torch is the optional rl extra
    import torch

    old = source.policy.state_dict()
    new = model.policy.state_dict()
    with torch.no_grad():
        for key, value in old.items():
            target = new.get(key)
            if target is not None and target.shape == value.shape:
                target.copy_(value)
            elif target is not None and key.endswith("stem.weight"):
                if target.shape[0] != value.shape[0] or target.shape[2:] != value.shape[2:]:
                    raise ValueError(f"warm start: {key} {tuple(value.shape)} does not fit")
                target.zero_()
                target[:, : value.shape[1]] = value
            else:
                raise ValueError(f"warm start: the networks differ at {key}")
    model.policy.load_state_dict(new)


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
def torch_threads(threads: int | None) -> Iterator[None]:
    """Run the block with ``threads`` intra-op torch threads, restoring the count after."""
    if threads is None:
        yield
        return
    # torch is the optional rl extra
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
