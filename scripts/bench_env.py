"""Env throughput: AgriSpray-v0 (masked random policy) beside FrozenLake-v1, same run.

Only ``env.step`` / ``env.reset`` are timed (the policy's choice is not), every env is built with
``gym.make`` (same wrapper stack), and the ratio of per-step costs is printed. The default 6x6
(paper) env is timed, then the scale field (default the canonical ``irregular-100x100`` of
:func:`agri_gym.generators.scale_suite`) in both observation modes: construction, reset and
step rates and the bytes of one observation. Also times ``score_tour`` on random valid 6x6
tours. Writes a JSON under ``results/``.

    python scripts/bench_env.py [--steps 50000] [--scale irregular-100x100] [--out ...]
    python scripts/bench_env.py --scale rect-50x50 --scale-steps 20000   # before the geometry
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import agri_gym
from agri_gym import Field, score_tour
from agri_gym.generators import parse_size, realistic_field, scale_suite


def time_env(env: gym.Env[Any, Any], steps: int, seed: int, masked: bool) -> dict[str, float]:
    """Steps/s of a random policy (masked: uniform over valid actions), resets included."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    _, info = env.reset(seed=seed)
    first_reset = time.perf_counter() - t0
    elapsed = 0.0
    resets = 0
    for _ in range(steps):
        if masked:
            valid = np.flatnonzero(info["action_mask"])
            action = int(valid[int(rng.integers(valid.size))])
        else:
            action = int(rng.integers(env.action_space.n))  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            _, info = env.reset()
            resets += 1
        elapsed += time.perf_counter() - t0
    return {"steps_per_s": steps / elapsed, "first_reset_s": first_reset, "resets": resets}


def obs_bytes(obs: Any) -> int:
    if isinstance(obs, dict):
        return sum(int(v.nbytes) for v in obs.values())
    return int(np.asarray(obs).nbytes)


def scale_field(name: str) -> Field:
    """``rect-RxC`` (a rectangle) or ``irregular-RxC`` (the scale suite's generator and seed)."""
    kind, _, size = name.partition("-")
    rows, cols = parse_size(size)
    if kind == "rect":
        return Field.rectangle(rows, cols, name=name)
    if kind == "irregular" and rows == cols:
        return scale_suite((rows,))[1]
    if kind == "irregular":
        return realistic_field(np.random.default_rng(rows * 1000 + cols), rows, cols, name=name)
    raise SystemExit(f"--scale must be rect-RxC or irregular-RxC, got {name!r}")


def time_scorer(n_tours: int, seed: int) -> float:
    field = Field.rectangle(6, 6)
    rng = np.random.default_rng(seed)
    others = np.arange(1, 36)
    tours = [np.concatenate([[0], rng.permutation(others)]) for _ in range(n_tours)]
    t0 = time.perf_counter()
    for tour in tours:
        score_tour(field, tour)
    return n_tours / (time.perf_counter() - t0)


def bench_scale(name: str, steps: int, seed: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    field = scale_field(name)
    out: dict[str, Any] = {
        "field": name,
        "targets": field.n_targets,
        "field_build_s": time.perf_counter() - t0,
    }
    for mode in ("window", "canvas"):
        t0 = time.perf_counter()
        env = gym.make("AgriSpray-v0", field=field, observation=mode)
        make_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=seed)
        reset_s = time.perf_counter() - t0
        n = steps if mode == "window" else max(1, steps // 10)
        rates = time_env(env, n, seed, masked=True)
        out[mode] = {
            "make_s": make_s,
            "reset_s": reset_s,
            "steps_per_s": rates["steps_per_s"],
            "steps": n,
            "obs_bytes": obs_bytes(obs),
        }
        print(
            f"{name} {mode:6s}: make {make_s:7.3f} s, reset {reset_s:6.3f} s, "
            f"{rates['steps_per_s']:10,.0f} steps/s over {n} steps, obs {obs_bytes(obs):,} B"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--scale", default="irregular-100x100", help="'none' to skip")
    parser.add_argument("--scale-steps", type=int, default=50_000)
    parser.add_argument("--tours", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/bench_env.json"))
    args = parser.parse_args()
    if args.steps <= 0 or args.tours <= 0 or args.scale_steps <= 0:
        parser.error("--steps, --scale-steps and --tours must be positive")

    time_env(gym.make("AgriSpray-v0"), 500, args.seed, masked=True)  # warm caches and imports
    agri = time_env(gym.make("AgriSpray-v0"), args.steps, args.seed, masked=True)["steps_per_s"]
    frozen = time_env(gym.make("FrozenLake-v1"), args.steps, args.seed, masked=False)
    frozen_rate = frozen["steps_per_s"]
    tours_per_s = time_scorer(args.tours, args.seed)
    ratio = frozen_rate / agri
    print(f"AgriSpray-v0 6x6 : {agri:12,.0f} steps/s (masked random policy)")
    print(f"FrozenLake-v1    : {frozen_rate:12,.0f} steps/s (random policy)")
    print(f"per-step cost ratio AgriSpray/FrozenLake = {ratio:.2f} (goal <= 2.0)")
    print(f"score_tour 6x6   : {tours_per_s:12,.0f} tours/s over {args.tours} tours")
    result: dict[str, Any] = {
        "agrispray_6x6_steps_per_s": agri,
        "frozenlake_steps_per_s": frozen_rate,
        "per_step_cost_ratio_agrispray_over_frozenlake": ratio,
        "goal_ratio_at_most": 2.0,
        "score_tour_6x6_tours_per_s": tours_per_s,
        "steps": args.steps,
        "python": platform.python_version(),
        "gymnasium": gym.__version__,
        "agri_gym": agri_gym.__version__,
    }
    if args.scale != "none":
        scale = bench_scale(args.scale, args.scale_steps, args.seed)
        scale["goals"] = {"reset_s_at_most": 1.0, "window_steps_per_s_at_least": 20_000}
        result["scale"] = scale
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
