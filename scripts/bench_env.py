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

Each env above is timed in one stretch, so a burst of another process's work during one env's
stretch moves its ratio by a third. The interleaved section (``--blocks``, default 20, 0 to
skip) is the robust figure: FrozenLake-v1, the 6x6 env and the scale field's window env under
both policies (the same policies, field and observation as above), each stepped in
``--blocks`` short blocks of ``--block-steps`` steps, taking turns (the order reversed every
other block), their episodes running on across blocks. Per env it reports the median over
blocks of steps per CPU-second; per AgriSpray env the ratio of FrozenLake's median to its
median (the per-step cost ratio), the smallest, median and largest ratio of the blocks' pairs
(block ``i`` of FrozenLake and block ``i`` of the env, timed a fraction of a second apart),
how many pairs are within the goal, and the ratio of the fastest blocks (FrozenLake's fastest
over the env's fastest: the blocks no burst slowed, the steadiest figure from run to run). The
single-stretch figures are kept beside it.

    PYTHONPATH=. OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench_env.py \
        --steps 30000 --tours 100 --scale-steps 30000 --canvas-steps 50 --blocks 20
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import agri_gym
from agri_gym import Field, score_tour
from agri_gym.files import atomic_write_text
from agri_gym.generators import parse_size, realistic_field, scale_suite


class Stepper:
    """One env under one random policy, stepped in blocks; its episodes run on across blocks.

    ``masked``: uniform over the valid actions; ``local > 0``: uniform over the valid actions
    within ``local`` cells of the UAV (what a trained policy mostly does), any valid one when
    none is left there; else uniform over the whole action space. Only ``env.step`` /
    ``env.reset`` are timed, in wall time and in this thread's CPU time.
    """

    def __init__(self, env: gym.Env[Any, Any], seed: int, masked: bool, local: int = 0) -> None:
        self.env, self.masked, self.local = env, masked, local
        self.rng = np.random.default_rng(seed)
        t0 = time.perf_counter()
        _, self.info = env.reset(seed=seed)
        self.first_reset_s = time.perf_counter() - t0

    def run(self, steps: int) -> tuple[float, float, int]:
        """Step ``steps`` times: (wall seconds, CPU seconds, resets)."""
        env, rng, base, local = self.env, self.rng, self.env.unwrapped, self.local
        info, n_actions = self.info, env.action_space.n  # type: ignore[attr-defined]
        wall = cpu = 0.0
        resets = 0
        for _ in range(steps):
            action = (
                pick_action(rng, base, info, local) if self.masked else int(rng.integers(n_actions))
            )
            t0, c0 = time.perf_counter(), time.thread_time()
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                _, info = env.reset()
                resets += 1
            cpu += time.thread_time() - c0
            wall += time.perf_counter() - t0
        self.info = info
        return wall, cpu, resets


def time_env(
    env: gym.Env[Any, Any], steps: int, seed: int, masked: bool, local: int = 0
) -> dict[str, float]:
    """Steps/s of a random policy (:class:`Stepper`) in one stretch, resets included.

    In wall time and in this thread's CPU time; the CPU-time rate is the fair one on a shared
    machine.
    """
    stepper = Stepper(env, seed, masked, local)
    wall, cpu, resets = stepper.run(steps)
    return {
        "steps_per_s": steps / wall,
        "steps_per_cpu_s": steps / max(cpu, 1e-9),
        "first_reset_s": stepper.first_reset_s,
        "resets": resets,
    }


def interleaved(
    steppers: dict[str, Stepper], blocks: int, steps: int, goals: dict[str, float]
) -> dict[str, Any]:
    """Step every env in turns, ``blocks`` blocks of ``steps`` steps (see the module docstring).

    The first entry of ``steppers`` is the reference (FrozenLake); ``goals`` holds the ratio
    goal of each other entry. Each stepper is warmed by ``min(steps, 500)`` untimed steps.
    """
    names = list(steppers)
    for stepper in steppers.values():
        stepper.run(min(steps, 500))
    rates: dict[str, list[float]] = {name: [] for name in names}
    for block in range(blocks):
        for name in names if block % 2 == 0 else names[::-1]:
            _, cpu, _ = steppers[name].run(steps)
            rates[name].append(steps / max(cpu, 1e-9))
    ref = names[0]
    out: dict[str, Any] = {"blocks": blocks, "block_steps": steps, "reference": ref}
    for name in names:
        row: dict[str, Any] = {
            "steps_per_cpu_s_median": statistics.median(rates[name]),
            "steps_per_cpu_s_blocks": rates[name],
        }
        if name != ref:
            pairs = [f / a for f, a in zip(rates[ref], rates[name], strict=True)]
            row.update(
                ratio_of_medians=statistics.median(rates[ref]) / row["steps_per_cpu_s_median"],
                pair_ratio_min=min(pairs),
                pair_ratio_median=statistics.median(pairs),
                pair_ratio_max=max(pairs),
                # the blocks a burst spared: the steadiest figure on a shared machine
                ratio_of_fastest=max(rates[ref]) / max(rates[name]),
                pairs_within_goal=sum(r <= goals[name] for r in pairs),
                goal_ratio_at_most=goals[name],
            )
        out[name] = row
    return out


def print_interleaved(result: dict[str, Any]) -> None:
    print(
        f"interleaved: {result['blocks']} blocks of {result['block_steps']:,} steps per env, "
        "in turns; steps per CPU-s, median over blocks"
    )
    for name, row in result.items():
        if not isinstance(row, dict):
            continue
        line = f"  {name:34s}: {row['steps_per_cpu_s_median']:9,.0f}"
        if "ratio_of_medians" in row:
            line += (
                f"; ratio {row['ratio_of_medians']:.2f} (block pairs {row['pair_ratio_min']:.2f}"
                f" / {row['pair_ratio_median']:.2f} / {row['pair_ratio_max']:.2f} min / median / "
                f"max, {row['pairs_within_goal']} of {result['blocks']} within "
                f"{row['goal_ratio_at_most']:g}; fastest blocks {row['ratio_of_fastest']:.2f})"
            )
        print(line)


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


def bench_scale(
    name: str, steps: int, canvas_steps: int, seed: int
) -> tuple[dict[str, Any], Field]:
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
    return out, field


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--scale", default="irregular-100x100", help="'none' to skip")
    parser.add_argument("--scale-steps", type=int, default=50_000)
    parser.add_argument("--canvas-steps", type=int, default=300, help="canvas mode at scale")
    parser.add_argument("--tours", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--blocks", type=int, default=20, help="interleaved blocks; 0 to skip")
    parser.add_argument("--block-steps", type=int, default=1500, help="steps per env per block")
    parser.add_argument("--out", type=Path, default=Path("results/bench_env.json"))
    args = parser.parse_args()
    if min(args.steps, args.tours, args.scale_steps, args.canvas_steps, args.block_steps) <= 0:
        parser.error(
            "--steps, --scale-steps, --canvas-steps, --tours and --block-steps must be positive"
        )
    if args.blocks < 0:
        parser.error("--blocks must be non-negative")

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
    steppers = {
        "FrozenLake-v1": Stepper(gym.make("FrozenLake-v1"), args.seed, masked=False),
        "AgriSpray-v0 6x6": Stepper(gym.make("AgriSpray-v0"), args.seed, masked=True),
    }
    goals = {"AgriSpray-v0 6x6": 2.0}
    if args.scale != "none":
        scale, field = bench_scale(args.scale, args.scale_steps, args.canvas_steps, args.seed)
        scale["goals"] = {
            "reset_s_at_most": 0.1,
            "window_steps_per_s_at_least": 20_000,
            "window_cost_ratio_to_frozenlake_at_most": 3.0,
        }
        # the single-stretch figure (FrozenLake's one stretch above against each policy's)
        for policy in ("uniform", "local"):
            row = scale[f"window_{policy}"]
            row["cost_ratio_to_frozenlake_cpu"] = frozen["steps_per_cpu_s"] / row["steps_per_cpu_s"]
        print(
            f"{args.scale} window per-step cost ratio to FrozenLake (CPU, one stretch each): "
            f"uniform {scale['window_uniform']['cost_ratio_to_frozenlake_cpu']:.2f}, "
            f"local {scale['window_local']['cost_ratio_to_frozenlake_cpu']:.2f} (goal <= 3.0)"
        )
        result["scale"] = scale
        for policy, local in (("uniform", 0), ("local 7", 7)):
            name = f"{args.scale} window {policy}"
            env = gym.make("AgriSpray-v0", field=field, observation="window")
            steppers[name] = Stepper(env, args.seed, masked=True, local=local)
            goals[name] = 3.0
    if args.blocks:
        result["interleaved"] = interleaved(steppers, args.blocks, args.block_steps, goals)
        print_interleaved(result["interleaved"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
