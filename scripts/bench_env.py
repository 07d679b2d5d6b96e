"""Env throughput: AgriSpray-v0 (masked random policy) beside FrozenLake-v1, same run.

Only ``env.step`` / ``env.reset`` are timed (the policy's choice is not), every env is built with
``gym.make`` (same wrapper stack), and the ratio of per-step costs is printed. The default 6x6
(paper) env is timed, then the scale field (default the canonical ``irregular-100x100`` of
:func:`agri_gym.generators.scale_suite`) in both observation modes: construction, reset and
step rates and the bytes of one observation. Also times ``score_tour`` on random valid 6x6
tours. Writes a JSON under ``results/``.

    PYTHONPATH=. python scripts/bench_env.py [--steps 50000] [--scale irregular-100x100]
    PYTHONPATH=. python scripts/bench_env.py --scale rect-100x100 --scale-steps 20000

Rates are given in wall time and per CPU-second of the stepping thread (``time.thread_time``):
on a shared machine only the second is comparable between runs.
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
from agri_gym.files import atomic_write_text
from agri_gym.generators import parse_size, realistic_field, scale_suite


def time_env(
    env: gym.Env[Any, Any], steps: int, seed: int, masked: bool, local: int = 0
) -> dict[str, float]:
    """Steps/s of a random policy, resets included, in wall time and in this thread's CPU time.

    ``masked``: uniform over the valid actions; ``local > 0``: uniform over the valid actions
    within ``local`` cells of the UAV (what a trained policy mostly does), any valid one when
    none is left there. The CPU-time rate is the fair one on a shared machine.
    """
    rng = np.random.default_rng(seed)
    base = env.unwrapped
    t0 = time.perf_counter()
    _, info = env.reset(seed=seed)
    first_reset = time.perf_counter() - t0
    wall = cpu = 0.0
    resets = 0
    for _ in range(steps):
        n_actions = env.action_space.n  # type: ignore[attr-defined]
        action = pick_action(rng, base, info, local) if masked else int(rng.integers(n_actions))
        t0, c0 = time.perf_counter(), time.thread_time()
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            _, info = env.reset()
            resets += 1
        cpu += time.thread_time() - c0
        wall += time.perf_counter() - t0
    return {
        "steps_per_s": steps / wall,
        "steps_per_cpu_s": steps / max(cpu, 1e-9),
        "first_reset_s": first_reset,
        "resets": resets,
    }


def pick_action(rng: np.random.Generator, base: Any, info: dict[str, Any], local: int) -> int:
    mask = info["action_mask"]
    if local:
        h, w = base.canvas
        r, c = divmod(int(base.cell_to_action(info["tour"][-1])), w)
        r0, c0 = max(0, r - local), max(0, c - local)
        near = mask.reshape(h, w)[r0 : r + local + 1, c0 : c + local + 1]
        idx = np.flatnonzero(near)
        if idx.size:
            rr, cc = divmod(int(idx[int(rng.integers(idx.size))]), near.shape[1])
            return (r0 + rr) * w + c0 + cc
    valid = np.flatnonzero(mask)
    return int(valid[int(rng.integers(valid.size))])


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


def bench_scale(name: str, steps: int, canvas_steps: int, seed: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    field = scale_field(name)
    out: dict[str, Any] = {
        "field": name,
        "targets": field.n_targets,
        "field_build_s": time.perf_counter() - t0,
    }
    runs = (
        ("window", "uniform", steps, 0),
        ("window", "local", steps, 7),
        ("canvas", "uniform", canvas_steps, 0),
    )
    envs: dict[str, Any] = {}
    for mode, policy, n, local in runs:
        row: dict[str, Any] = {}
        if mode not in envs:
            t0 = time.perf_counter()
            envs[mode] = gym.make("AgriSpray-v0", field=field, observation=mode)
            row["make_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            obs, _ = envs[mode].reset(seed=seed)
            row["reset_s"] = time.perf_counter() - t0
            row["obs_bytes"] = obs_bytes(obs)
        rates = time_env(envs[mode], n, seed, masked=True, local=local)
        row.update(steps=n, steps_per_s=rates["steps_per_s"])
        row["steps_per_cpu_s"] = rates["steps_per_cpu_s"]
        out[f"{mode}_{policy}"] = row
        extra = (
            f"make {row['make_s']:6.2f} s, reset {row['reset_s']:6.3f} s, "
            f"obs {row['obs_bytes']:,} B; "
            if "make_s" in row
            else ""
        )
        print(
            f"{name} {mode:6s} {policy:7s}: {extra}{row['steps_per_s']:9,.0f} steps/s wall, "
            f"{row['steps_per_cpu_s']:9,.0f} per CPU-s ({n} steps)"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--scale", default="irregular-100x100", help="'none' to skip")
    parser.add_argument("--scale-steps", type=int, default=50_000)
    parser.add_argument("--canvas-steps", type=int, default=300, help="canvas mode at scale")
    parser.add_argument("--tours", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/bench_env.json"))
    args = parser.parse_args()
    if min(args.steps, args.tours, args.scale_steps, args.canvas_steps) <= 0:
        parser.error("--steps, --scale-steps, --canvas-steps and --tours must be positive")

    time_env(gym.make("AgriSpray-v0"), 500, args.seed, masked=True)  # warm caches and imports
    agri_run = time_env(gym.make("AgriSpray-v0"), args.steps, args.seed, masked=True)
    frozen = time_env(gym.make("FrozenLake-v1"), args.steps, args.seed, masked=False)
    agri, frozen_rate = agri_run["steps_per_s"], frozen["steps_per_s"]
    tours_per_s = time_scorer(args.tours, args.seed)
    ratio = frozen_rate / agri
    cpu_ratio = frozen["steps_per_cpu_s"] / agri_run["steps_per_cpu_s"]
    print(
        f"AgriSpray-v0 6x6 : {agri:12,.0f} steps/s wall, "
        f"{agri_run['steps_per_cpu_s']:12,.0f} per CPU-s (masked random policy)"
    )
    print(
        f"FrozenLake-v1    : {frozen_rate:12,.0f} steps/s wall, "
        f"{frozen['steps_per_cpu_s']:12,.0f} per CPU-s (random policy)"
    )
    print(
        f"per-step cost ratio AgriSpray/FrozenLake = {ratio:.2f} wall, {cpu_ratio:.2f} CPU "
        "(goal <= 2.0)"
    )
    print(f"score_tour 6x6   : {tours_per_s:12,.0f} tours/s over {args.tours} tours")
    result: dict[str, Any] = {
        "agrispray_6x6_steps_per_s": agri,
        "frozenlake_steps_per_s": frozen_rate,
        "per_step_cost_ratio_agrispray_over_frozenlake": ratio,
        "per_step_cpu_cost_ratio_agrispray_over_frozenlake": cpu_ratio,
        "agrispray_6x6_steps_per_cpu_s": agri_run["steps_per_cpu_s"],
        "frozenlake_steps_per_cpu_s": frozen["steps_per_cpu_s"],
        "goal_ratio_at_most": 2.0,
        "score_tour_6x6_tours_per_s": tours_per_s,
        "steps": args.steps,
        "python": platform.python_version(),
        "gymnasium": gym.__version__,
        "agri_gym": agri_gym.__version__,
    }
    if args.scale != "none":
        scale = bench_scale(args.scale, args.scale_steps, args.canvas_steps, args.seed)
        scale["goals"] = {"reset_s_at_most": 1.0, "window_steps_per_s_at_least": 20_000}
        result["scale"] = scale
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
