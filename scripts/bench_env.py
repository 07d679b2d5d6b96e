"""Env throughput: AgriSpray-v0 (6x6, masked random policy) beside FrozenLake-v1, same run.

Only ``env.step`` / ``env.reset`` are timed (the policy's choice is not), both envs are built with
``gym.make`` (same wrapper stack), and the ratio of per-step costs is printed. Also times
``score_tour`` on 10,000 random valid 6x6 tours. Writes a JSON under ``results/``.

    python scripts/bench_env.py [--steps 50000] [--out results/bench_env.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import agri_gym
from agri_gym import Field, score_tour


def time_env(env_id: str, steps: int, seed: int, masked: bool, **kwargs: object) -> float:
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    elapsed = 0.0
    for _ in range(steps):
        if masked:
            action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        else:
            action = int(rng.integers(env.action_space.n))
        t0 = time.perf_counter()
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            _, info = env.reset()
        elapsed += time.perf_counter() - t0
    return steps / elapsed


def time_scorer(n_tours: int, seed: int) -> float:
    field = Field.rectangle(6, 6)
    rng = np.random.default_rng(seed)
    others = np.arange(1, 36)
    tours = [np.concatenate([[0], rng.permutation(others)]) for _ in range(n_tours)]
    t0 = time.perf_counter()
    for tour in tours:
        score_tour(field, tour)
    return n_tours / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--tours", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/bench_env.json"))
    args = parser.parse_args()
    if args.steps <= 0 or args.tours <= 0:
        parser.error("--steps and --tours must be positive")

    time_env("AgriSpray-v0", 500, args.seed, masked=True)  # warm caches and imports
    agri = time_env("AgriSpray-v0", args.steps, args.seed, masked=True)
    frozen = time_env("FrozenLake-v1", args.steps, args.seed, masked=False)
    tours_per_s = time_scorer(args.tours, args.seed)
    ratio = frozen / agri
    result = {
        "agrispray_6x6_steps_per_s": agri,
        "frozenlake_steps_per_s": frozen,
        "per_step_cost_ratio_agrispray_over_frozenlake": ratio,
        "goal_ratio_at_most": 2.0,
        "score_tour_6x6_tours_per_s": tours_per_s,
        "steps": args.steps,
        "python": platform.python_version(),
        "gymnasium": gym.__version__,
        "agri_gym": agri_gym.__version__,
    }
    print(f"AgriSpray-v0 6x6 : {agri:12,.0f} steps/s (masked random policy)")
    print(f"FrozenLake-v1    : {frozen:12,.0f} steps/s (random policy)")
    print(f"per-step cost ratio AgriSpray/FrozenLake = {ratio:.2f} (goal <= 2.0)")
    print(f"score_tour 6x6   : {tours_per_s:12,.0f} tours/s over {args.tours} tours")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
