"""Environment steps per second from Python: marvel's `marvel/Hopper-v2` (MuJoCo 2.2 through
marvel's FFI) against gymnasium's `Hopper-v5` (the `mujoco` pip wheel), one environment and a
vector env, with the same random actions and steps counted the same way, measured in the same
run with the two libraries interleaved (A/B per repeat) so that load on the machine affects
both alike. Also each library's bare physics loop (`mj_step` with zero control), to separate
MuJoCo's cost from the environment and wrapper code around it.

    .venv/bin/python python/bench/env_speed.py [--steps 20000] [--num-envs 8] [--repeats 3]

Counting: an environment step is one `step` call of one environment (a vector step of N envs
counts N); resets (explicit, or gymnasium's autoreset) are not counted but their time is
included. Actions are uniform in [-1, 1]^3 from one seeded generator, the same array for both.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import gymnasium
import mujoco
import numpy as np

import marvel


def single(env_id: str, actions: np.ndarray) -> float:
    env = gymnasium.make(env_id)
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    seconds = time.perf_counter() - start
    env.close()
    return len(actions) / seconds


def vector(make, actions: np.ndarray) -> float:
    envs = make()
    envs.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        envs.step(a)
    seconds = time.perf_counter() - start
    envs.close()
    return actions.shape[0] * actions.shape[1] / seconds


def bare_gymnasium(steps: int) -> float:
    env = gymnasium.make("Hopper-v5").unwrapped
    model, data = env.model, env.data
    mujoco.mj_resetData(model, data)
    step = mujoco.mj_step
    start = time.perf_counter()
    for _ in range(steps):
        step(model, data)
    return steps / (time.perf_counter() - start)


def bare_marvel(steps: int) -> float:
    return steps / marvel._native.physics_steps("hopper", steps)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=20000, help="single-env steps per measurement")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--vector-steps", type=int, default=2000, help="vector steps per measurement")
    p.add_argument("--bare-steps", type=int, default=200000, help="mj_step calls per measurement")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None, help="marvel vector env threads (default: one per core)")
    args = p.parse_args()

    rng = np.random.default_rng(0)
    acts = rng.uniform(-1.0, 1.0, size=(args.steps, 3))
    vacts = rng.uniform(-1.0, 1.0, size=(args.vector_steps, args.num_envs, 3))
    n = args.num_envs

    cases = {
        "single: marvel/Hopper-v2": lambda: single("marvel/Hopper-v2", acts),
        "single: gymnasium Hopper-v5": lambda: single("Hopper-v5", acts),
        f"vector {n}: marvel.vector (Rust threads)": lambda: vector(
            lambda: marvel.vector.make("marvel/Hopper-v2", num_envs=n, threads=args.threads), vacts
        ),
        f"vector {n}: SyncVectorEnv of marvel/Hopper-v2": lambda: vector(
            lambda: gymnasium.vector.SyncVectorEnv(
                [lambda: gymnasium.make("marvel/Hopper-v2") for _ in range(n)]
            ),
            vacts,
        ),
        f"vector {n}: gymnasium SyncVectorEnv Hopper-v5": lambda: vector(
            lambda: gymnasium.vector.SyncVectorEnv(
                [lambda: gymnasium.make("Hopper-v5") for _ in range(n)]
            ),
            vacts,
        ),
        f"vector {n}: gymnasium AsyncVectorEnv Hopper-v5": lambda: vector(
            lambda: gymnasium.vector.AsyncVectorEnv(
                [lambda: gymnasium.make("Hopper-v5") for _ in range(n)]
            ),
            vacts,
        ),
        "bare mj_step: marvel (MuJoCo 2.2, Rust loop)": lambda: bare_marvel(args.bare_steps),
        "bare mj_step: mujoco pip (Python loop)": lambda: bare_gymnasium(args.bare_steps),
    }
    rates = {k: [] for k in cases}
    for _ in range(args.repeats):
        for name, case in cases.items():
            rates[name].append(case())

    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"nproc {os.cpu_count()}, load {open('/proc/loadavg').read().split()[:3]}, "
          f"marvel {marvel.__version__}, gymnasium {gymnasium.__version__}, mujoco {mujoco.__version__}, "
          f"python {sys.version.split()[0]}, {args.repeats} repeats (median)")
    print()
    print("| case | steps/s (median) | per repeat |")
    print("|---|---:|---|")
    for k in cases:
        per = ", ".join(f"{r:,.0f}" for r in rates[k])
        print(f"| {k} | {med[k]:,.0f} | {per} |")
    print()

    def ratio(a: str, b: str) -> str:
        per = [x / y for x, y in zip(rates[a], rates[b])]
        return f"{statistics.median(per):.2f}x (per repeat: {', '.join(f'{r:.2f}' for r in per)})"

    keys = list(cases)
    print("| ratio (same repeat) | value |")
    print("|---|---|")
    print(f"| single env: marvel / gymnasium | {ratio(keys[0], keys[1])} |")
    print(f"| vector: marvel.vector / gymnasium Sync | {ratio(keys[2], keys[4])} |")
    print(f"| vector: marvel.vector / gymnasium Async | {ratio(keys[2], keys[5])} |")
    print(f"| vector: marvel.vector / Sync of marvel envs | {ratio(keys[2], keys[3])} |")
    print(f"| bare mj_step: marvel / mujoco pip | {ratio(keys[6], keys[7])} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
