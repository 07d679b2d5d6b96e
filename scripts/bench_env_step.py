"""Per-step CPU time of AgriSpray-v0's window env, in blocks: robust to a shared machine's bursts.

``scripts/bench_env.py`` times one stretch of steps per policy, so a burst of another process's
work during it moves the figure by a third. This times ``--blocks`` stretches of ``--block``
steps each (``time.thread_time`` of the stepping thread around ``env.step`` / ``env.reset``
only, the policy's choice untimed, as there) and prints the fastest block, the first quartile
and the median in microseconds per step: compare the fastest blocks of two versions run one
after the other.

    PYTHONPATH=. OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench_env_step.py
    PYTHONPATH=. python scripts/bench_env_step.py --local 7 --blocks 20
"""

from __future__ import annotations

import argparse
import statistics

import gymnasium as gym
from bench_env import Stepper, scale_field  # the sibling script: same field, same policy


def block_times_us(env: gym.Env, blocks: int, block: int, seed: int, local: int) -> list[float]:
    """Microseconds of thread CPU time per step in each block, sorted."""
    stepper = Stepper(env, seed, masked=True, local=local)
    return sorted(stepper.run(block)[1] / block * 1e6 for _ in range(blocks))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", default="irregular-100x100")
    parser.add_argument("--window", type=int, default=15)
    parser.add_argument("--local", type=int, default=0, help="0: masked uniform random")
    parser.add_argument("--blocks", type=int, default=12)
    parser.add_argument("--block", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if min(args.blocks, args.block) <= 0 or args.local < 0:
        parser.error("--blocks and --block must be positive, --local non-negative")
    field = scale_field(args.scale)
    env = gym.make("AgriSpray-v0", field=field, observation="window", window=args.window)
    times = block_times_us(env, args.blocks, args.block, args.seed, args.local)
    policy = f"random within {args.local} cells" if args.local else "masked uniform random"
    print(
        f"{args.scale} window {args.window}, {policy}: per step fastest block "
        f"{times[0]:.1f} us, first quartile {times[len(times) // 4]:.1f} us, "
        f"median {statistics.median(times):.1f} us ({args.blocks} x {args.block} steps)"
    )


if __name__ == "__main__":
    main()
