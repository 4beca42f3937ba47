"""Env steps per second: DVSA-Torque-v0 against Pendulum-v1 (single) and CartPole-v1 (vector).

Usage::

    python benchmarks/env_speed.py            # full run, prints a Markdown table
    python benchmarks/env_speed.py --quick    # fewer steps (smoke test)
    python benchmarks/env_speed.py --json out.json

All figures come from one run on one machine; the ratios are what the floors are about:
single env >= 0.5x Pendulum-v1, vector env at N = 4096 >= 0.5x CartPole-v1's native vector env.
Each measurement steps random (pre-sampled) actions and resets when an episode ends, after 5
warm-up steps (so that a one-time compilation or cache load of numba kernels is not counted).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

import gymnasium as gym
import numpy as np

import dvsa_gym  # noqa: F401  (registers DVSA-Torque-v0)

VECTOR_SIZES = (1, 64, 1024, 4096)


def single_env_rate(env_id: str, steps: int, **kwargs) -> float:
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(0)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(256)]
    for i in range(5):  # warm-up
        env.step(actions[i])
    start = time.perf_counter()
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[i % 256])
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def vector_env_rate(env_id: str, num_envs: int, env_steps: int, **kwargs) -> float:
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    env.action_space.seed(0)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(16)]
    iterations = max(20, env_steps // num_envs)
    for i in range(5):  # warm-up
        env.step(actions[i % 16])
    start = time.perf_counter()
    for i in range(iterations):
        env.step(actions[i % 16])
    rate = iterations * num_envs / (time.perf_counter() - start)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (smoke test)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args()
    single_steps = 5_000 if args.quick else 60_000
    vector_steps = 200_000 if args.quick else 4_000_000

    results: dict[str, object] = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
    }
    pendulum = single_env_rate("Pendulum-v1", single_steps)
    dvsa = single_env_rate("DVSA-Torque-v0", single_steps)
    results["single"] = {"Pendulum-v1": pendulum, "DVSA-Torque-v0": dvsa, "ratio": dvsa / pendulum}
    vector = {}
    for n in VECTOR_SIZES:
        cartpole = vector_env_rate("CartPole-v1", n, vector_steps)
        ours = vector_env_rate("DVSA-Torque-v0", n, vector_steps)
        vector[n] = {"CartPole-v1": cartpole, "DVSA-Torque-v0": ours, "ratio": ours / cartpole}
    results["vector"] = vector

    print("| env | N | DVSA-Torque-v0 [steps/s] | reference [steps/s] | ratio |")
    print("|---|---|---|---|---|")
    print(
        f"| single (gym.make, default wrappers) vs Pendulum-v1 | 1 | {dvsa:,.0f} | "
        f"{pendulum:,.0f} | {dvsa / pendulum:.2f} |"
    )
    for n, row in vector.items():
        print(
            f"| native vector vs CartPole-v1 vector | {n} | {row['DVSA-Torque-v0']:,.0f} | "
            f"{row['CartPole-v1']:,.0f} | {row['ratio']:.2f} |"
        )
    if args.json:
        directory = os.path.dirname(os.path.abspath(args.json))
        with tempfile.NamedTemporaryFile("w", dir=directory, delete=False, suffix=".tmp") as f:
            json.dump(results, f, indent=2)
        os.replace(f.name, args.json)


if __name__ == "__main__":
    main()
