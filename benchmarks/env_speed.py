"""Speed of the env, its resets, the residual env and PPO training, each against a Gymnasium or
stable-baselines3 counterpart measured in the same run: the one source of README's speed table.

Usage::

    python benchmarks/env_speed.py            # full run (3 repeats, medians), Markdown table
    python benchmarks/env_speed.py --quick    # fewer steps, 1 repeat (smoke test)
    python benchmarks/env_speed.py --json out.json
    python benchmarks/env_speed.py --only long   # only the long runs at N = 4096
    python benchmarks/env_speed.py --fresh-processes   # each repeat in a new process

Cases (ratio = ours / counterpart, or counterpart / ours for times, so > 1 is faster):

- ``single``: ``gym.make("DVSA-Torque-v0")`` with its default wrappers against
  ``gym.make("Pendulum-v1")``, random (pre-sampled) Dict actions, reset when an episode ends;
- ``vector``: ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` against
  Gymnasium's ``CartPoleVectorEnv`` at N = 1, 64, 1024, 4096 (short runs, no refills);
- ``vector long``: N = 4096 over 20,500 steps (--quick: 0.05 s episodes, 1,100 steps), so the
  run includes 20 scenario-window refills and an autoreset of every row; ``CartPoleVectorEnv``
  and the two DVSA runs take turns of 2,050 steps (10 rounds), so that the VM's drift in speed
  hits all three alike (before 2026-12-24 they ran one after the other);
- ``vector long, ideal``: the same run with ``nonidealities="ideal"`` (no sensor noise, like
  CartPole), and ``sensor noise alone``: the rate that drawing the realistic preset's noise
  allows by itself (3 float64 normals per row and step from each row's own Generator, compiled
  as the env draws it, and with one NumPy call per row as it was drawn before), the floor under
  the realistic runs;
- ``reset``: a 1024-row vector reset with each non-ideality preset (seconds) against
  ``CartPoleVectorEnv``'s 1024-row reset;
- ``residual``: ``gym.make("DVSA-TorqueResidual-v0")`` (the drc-i base at 10 kHz, zero
  residual) against ``Pendulum-v1``;
- ``ppo``: SB3 PPO with ``train.py``'s defaults (64 envs, n_steps 128, batch 1024, 5 epochs,
  64-64 MLP, 1 torch thread) on the training envs ``train.py`` builds (base ``arc``, the envelope:
  four blocks, one per sensor preset), in agent decisions per second, against the same PPO on 64
  ``Pendulum-v1`` in SB3's ``DummyVecEnv``; with the share of wall time in the env
  (``step_wait``), the policy (the rest of the rollout) and the update (``train``); and the same
  PPO on the earlier default's task (``drc-i``, ``random``, ``training``: one block), so that a
  slower code path and a costlier task are told apart;
- ``torch threads``: one call of the 25-64-64-1 MLP on 16 rows, and one Adam step on 1024 rows,
  with 1 thread against torch's default of 2 (why ``train.py`` and ``evaluate.py`` use 1).

Each measurement runs 5 warm-up steps first (numba's one-time compilation or cache load is not
counted). On this VM the threaded long run's rate is bimodal from one process to the next
(README, "Speed"), so the repeats of one process can all land in one mode:
``--fresh-processes`` runs each repeat in a new (spawned) process, and its medians are over
processes. Floors (issue 15): single >= 0.9; vector long at N = 4096 >= 0.8; training-preset
reset <= 0.25 s; residual >= 10,000 steps/s.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # train.py, agents, dvsa_gym

import agents.residual  # noqa: E402, F401  (registers DVSA-TorqueResidual-v0)
import dvsa_gym  # noqa: E402, F401  (registers DVSA-Torque-v0)
from dvsa_gym import kernels  # noqa: E402
from dvsa_gym.generators import RowGenerators, draw_standard_normal  # noqa: E402

VECTOR_SIZES = (1, 64, 1024, 4096)
LONG_N = 4096
LONG_ROUNDS = 10
"""Turns of the long runs (``interleaved_vector_rates``): 2,050 steps of each env per turn."""
PRESETS = ("ideal", "realistic", "training")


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


def vector_env_rate(env_id: str, num_envs: int, iterations: int, **kwargs) -> float:
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    env.action_space.seed(0)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(16)]
    for i in range(5):  # warm-up
        env.step(actions[i % 16])
    start = time.perf_counter()
    for i in range(iterations):
        env.step(actions[i % 16])
    rate = iterations * num_envs / (time.perf_counter() - start)
    env.close()
    return rate


def interleaved_vector_rates(
    cases: dict[str, tuple[str, dict]], num_envs: int, iterations: int, rounds: int
) -> dict[str, float]:
    """Env-steps/s of several vector envs (``cases``: label -> (env id, kwargs)) over
    ``iterations`` steps each, taken in ``rounds`` turns of ``iterations // rounds`` steps per
    env, so that a drift of the machine's speed (seconds on this VM) hits each env alike; each
    env still runs its steps in order, so its refills and autoresets are those of one long run."""
    envs = {}
    for label, (env_id, kwargs) in cases.items():
        env = gym.make_vec(
            env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
        )
        env.action_space.seed(0)
        env.reset(seed=0)
        actions = [env.action_space.sample() for _ in range(16)]
        for i in range(5):  # warm-up
            env.step(actions[i % 16])
        envs[label] = (env, actions)
    seconds = dict.fromkeys(cases, 0.0)
    per_round = iterations // rounds
    for round_ in range(rounds):
        for label, (env, actions) in envs.items():
            start = time.perf_counter()
            for i in range(round_ * per_round, (round_ + 1) * per_round):
                env.step(actions[i % 16])
            seconds[label] += time.perf_counter() - start
    for env, _ in envs.values():
        env.close()
    return {label: rounds * per_round * num_envs / s for label, s in seconds.items()}


def noise_rate(num_envs: int, block: int = 256, compiled: bool = True) -> float:
    """Env-steps/s that drawing the realistic sensors' noise alone allows: 3 float64 standard
    normals per row and step, each row from its own PCG64 Generator in blocks of ``block``
    steps, as ``Simulator._refill_noise`` does (the env cannot go faster than this): with
    ``compiled``, all rows in one call of ``RowGenerators`` straight into the (block, N, 3)
    ring, on numba's threads in a batch of ``kernels.PARALLEL_MIN_ROWS`` rows or more (what the
    env does), else one NumPy ``standard_normal`` call per row (the same numbers, not placed in
    a ring)."""
    rngs = [np.random.default_rng(i) for i in range(num_envs)]
    rows = np.arange(num_envs)
    if compiled:
        generators, ring = RowGenerators(rngs), np.zeros((block, num_envs, 3))
        threaded = kernels.threaded(num_envs)
        draw = lambda: generators.standard_normal_ring(rows, ring, 0, threaded)  # noqa: E731
    else:
        blocks = np.empty((num_envs, block, 3))
        draw = lambda: draw_standard_normal(rngs, rows, blocks)  # noqa: E731
    draw()  # warm-up
    start = time.perf_counter()
    draw()
    return num_envs * block / (time.perf_counter() - start)


def reset_seconds(env_id: str, num_envs: int, **kwargs) -> float:
    """Wall time of one reset of all rows (after a first, warm-up reset)."""
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    env.reset(seed=0)
    start = time.perf_counter()
    env.reset(seed=1)
    seconds = time.perf_counter() - start
    env.close()
    return seconds


def ppo_rate(make_env: Callable[[], object], rollouts: int) -> dict[str, float]:
    """Decisions/s of SB3 PPO with train.py's defaults over ``rollouts`` rollouts + updates, and
    the share of wall time in the env, the policy and the update."""
    import torch

    from train import DEFAULTS, build_model

    torch.set_num_threads(1)
    env = make_env()
    with tempfile.TemporaryDirectory() as logdir:
        model = build_model(dict(DEFAULTS), env, tensorboard_log=logdir)
        spent = {"env": 0.0, "update": 0.0}

        def timed(name: str, function: Callable) -> Callable:
            def wrapper(*args, **kwargs):
                start = time.perf_counter()
                try:
                    return function(*args, **kwargs)
                finally:
                    spent[name] += time.perf_counter() - start

            return wrapper

        model.env.step_wait = timed("env", model.env.step_wait)
        model.train = timed("update", model.train)
        decisions = rollouts * DEFAULTS["n_steps"] * DEFAULTS["n_envs"]
        model.learn(DEFAULTS["n_steps"] * DEFAULTS["n_envs"])  # warm-up rollout + update
        spent.update(env=0.0, update=0.0)
        start = time.perf_counter()
        model.learn(decisions, reset_num_timesteps=False)
        wall = time.perf_counter() - start
    env.close()
    return {
        "decisions_per_s": decisions / wall,
        "env_share": spent["env"] / wall,
        "policy_share": (wall - spent["env"] - spent["update"]) / wall,
        "update_share": spent["update"] / wall,
    }


EARLIER_RECIPE = {"base": "drc-i", "scenario": "random", "nonidealities": "training"}
"""The task of ``train.py``'s defaults before they moved to the envelope (docs/envelope.md): the
row that shows whether the same task trains any slower."""


def residual_vec_env(**changes: object):
    """The training envs ``train.py`` builds with its defaults (``changes`` overriding them):
    for the default ``--nonidealities envelope``, four blocks, one per sensor preset."""
    from agents.residual.vec_env import training_vec_env
    from train import DEFAULTS, residual_config

    options = {**DEFAULTS, **changes}
    return training_vec_env(residual_config(options), options["n_envs"], seed=0)


def earlier_recipe_vec_env():
    return residual_vec_env(**EARLIER_RECIPE)


def pendulum_vec_env():
    from stable_baselines3.common.env_util import make_vec_env

    from train import DEFAULTS

    return make_vec_env("Pendulum-v1", n_envs=DEFAULTS["n_envs"], seed=0)


def torch_thread_times(threads: int) -> dict[str, float]:
    """Seconds per call of a 25-64-64-1 MLP on 16 rows, and per Adam step on 1024 rows."""
    import torch

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    net = torch.nn.Sequential(
        torch.nn.Linear(25, 64), torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(),
        torch.nn.Linear(64, 1),
    )  # fmt: skip
    optimizer = torch.optim.Adam(net.parameters())
    x = torch.randn(16, 25)
    with torch.no_grad():
        for _ in range(20):
            net(x)
        start = time.perf_counter()
        for _ in range(1000):
            net(x)
        inference = (time.perf_counter() - start) / 1000
    x, y = torch.randn(1024, 25), torch.randn(1024, 1)
    start = time.perf_counter()
    for _ in range(100):
        optimizer.zero_grad()
        ((net(x) - y) ** 2).mean().backward()
        optimizer.step()
    update = (time.perf_counter() - start) / 100
    torch.set_num_threads(1)
    return {"inference_16": inference, "update_1024": update}


GROUPS = ("single", "vector", "long", "reset", "residual", "ppo", "torch")
"""The case groups of ``--only`` (default: all): ``long`` is the two long runs and the noise
floor; ``single`` also measures the Pendulum-v1 rate that ``residual`` compares with."""


def measure(quick: bool, groups: tuple[str, ...] = GROUPS) -> dict[str, object]:
    """One repeat of every case of ``groups``."""
    single_steps = 5_000 if quick else 60_000
    vector_steps = 200_000 if quick else 4_000_000
    out: dict[str, object] = {}
    if "single" in groups or "residual" in groups:
        pendulum = single_env_rate("Pendulum-v1", single_steps)
    if "single" in groups:
        dvsa = single_env_rate("DVSA-Torque-v0", single_steps)
        out["single"] = {"reference": pendulum, "ours": dvsa}
    if "vector" in groups:
        out["vector"] = {}
        for n in VECTOR_SIZES:
            iterations = max(20, vector_steps // n)
            cartpole = vector_env_rate("CartPole-v1", n, iterations)
            ours = vector_env_rate("DVSA-Torque-v0", n, iterations)
            out["vector"][n] = {"reference": cartpole, "ours": ours}
    if "long" in groups:
        long = {"random_duration": 0.05} if quick else {}
        iterations = 1_100 if quick else 20_500
        rates = interleaved_vector_rates(
            {
                "reference": ("CartPole-v1", {}),
                "ours": ("DVSA-Torque-v0", long),
                "ideal": ("DVSA-Torque-v0", {"nonidealities": "ideal", **long}),
            },
            LONG_N,
            iterations,
            LONG_ROUNDS,
        )
        cartpole, ours = rates["reference"], rates["ours"]
        out["vector_long"] = {"reference": cartpole, "ours": ours, "iterations": iterations}
        out["vector_long_ideal"] = {"reference": cartpole, "ours": rates["ideal"]}
        out["noise"] = {"reference": cartpole, "ours": noise_rate(LONG_N)}
        out["noise_numpy"] = {"reference": cartpole, "ours": noise_rate(LONG_N, compiled=False)}
    if "reset" in groups:
        cartpole_reset = reset_seconds("CartPole-v1", 1024)
        out["reset"] = {
            preset: {"reference": cartpole_reset, "ours": reset_seconds("DVSA-Torque-v0", 1024,
                                                                        nonidealities=preset)}
            for preset in PRESETS
        }  # fmt: skip
    if "residual" in groups:
        residual = single_env_rate("DVSA-TorqueResidual-v0", single_steps // 3)
        out["residual"] = {"reference": pendulum, "ours": residual}
    if "ppo" in groups:
        rollouts = 1 if quick else 2
        out["ppo"] = {"reference": ppo_rate(pendulum_vec_env, rollouts)}
        out["ppo"]["ours"] = ppo_rate(residual_vec_env, rollouts)
        out["ppo_earlier"] = {"reference": out["ppo"]["reference"]}
        out["ppo_earlier"]["ours"] = ppo_rate(earlier_recipe_vec_env, rollouts)
    if "torch" in groups:
        out["torch_threads"] = {"reference": torch_thread_times(2), "ours": torch_thread_times(1)}
    return out


def median_of(runs: list[dict], *keys) -> float:
    values = []
    for run in runs:
        value = run
        for key in keys:
            value = value[key]
        values.append(value)
    return statistics.median(values)


def summarize(runs: list[dict]) -> list[dict[str, object]]:
    """Table rows: case, N, ours, reference, ratio (median over repeats of each, and of the
    per-repeat ratio)."""
    rows = []

    def add(case, n, unit, keys, ours_key=(), ref_key=(), faster_is_less=False):
        ours = median_of(runs, *keys, "ours", *ours_key)
        reference = median_of(runs, *keys, "reference", *ref_key)
        ratios = []
        for run in runs:
            value = run
            for key in keys:
                value = value[key]
            o, r = value["ours"], value["reference"]
            for key in ours_key:
                o = o[key]
            for key in ref_key:
                r = r[key]
            ratios.append(r / o if faster_is_less else o / r)
        rows.append(
            {"case": case, "N": n, "unit": unit, "ours": ours, "reference": reference,
             "ratio": statistics.median(ratios)}
        )  # fmt: skip

    measured = runs[0]
    if "single" in measured:
        add("single (gym.make, default wrappers) vs Pendulum-v1", 1, "steps/s", ("single",))
    for n in VECTOR_SIZES if "vector" in measured else ():
        add("native vector vs CartPoleVectorEnv", n, "steps/s", ("vector", n))
    if "vector_long" in measured:
        iterations = measured["vector_long"]["iterations"]
        add(
            f"native vector, {iterations:,} steps (refills + autoresets) vs CartPoleVectorEnv",
            LONG_N, "steps/s", ("vector_long",),
        )  # fmt: skip
        add(
            f"native vector, {iterations:,} steps, nonidealities='ideal' vs CartPoleVectorEnv",
            LONG_N, "steps/s", ("vector_long_ideal",),
        )  # fmt: skip
        add("sensor noise alone (3 normals/row/step, per-row PCG64, compiled) vs "
            "CartPoleVectorEnv", LONG_N, "steps/s", ("noise",))  # fmt: skip
        if "noise_numpy" in measured:
            add("the same noise, one NumPy call per row (before 2026-12-20) vs CartPoleVectorEnv",
                LONG_N, "steps/s", ("noise_numpy",))  # fmt: skip
    for preset in PRESETS if "reset" in measured else ():
        add(f"reset, nonidealities={preset!r} vs CartPoleVectorEnv reset", 1024, "s",
            ("reset", preset), faster_is_less=True)  # fmt: skip
    if "residual" in measured:
        add("residual env (gym.make) vs Pendulum-v1", 1, "steps/s", ("residual",))
    if "ppo" in measured:
        add("PPO, train.py defaults, vs SB3 PPO on Pendulum-v1 (DummyVecEnv)", 64,
            "decisions/s", ("ppo",), ("decisions_per_s",), ("decisions_per_s",))  # fmt: skip
        add("PPO, the earlier recipe's task (drc-i, random, training), vs the same", 64,
            "decisions/s", ("ppo_earlier",), ("decisions_per_s",),
            ("decisions_per_s",))  # fmt: skip
    for name, label in (("inference_16", "MLP call, 16 rows"), ("update_1024", "Adam step, 1024")):
        if "torch_threads" in measured:
            add(f"torch, 1 thread vs 2: {label}", 1, "s", ("torch_threads",), (name,), (name,),
                faster_is_less=True)  # fmt: skip
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps, 1 repeat (smoke test)")
    parser.add_argument("--repeat", type=int, help="repeats, medians reported (default 3)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    parser.add_argument(
        "--fresh-processes", action="store_true",
        help="run each repeat in a new process (medians over processes)",
    )  # fmt: skip
    parser.add_argument(
        "--only", nargs="+", choices=GROUPS, default=list(GROUPS), metavar="GROUP",
        help=f"measure only these case groups, of {list(GROUPS)} (default: all)",
    )  # fmt: skip
    args = parser.parse_args()
    repeats = args.repeat or (1 if args.quick else 3)
    groups = tuple(args.only)
    if args.fresh_processes:  # a new worker per repeat (maxtasksperchild=1), one at a time
        with multiprocessing.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
            runs = [pool.apply(measure, (args.quick, groups)) for _ in range(repeats)]
    else:
        runs = [measure(args.quick, groups) for _ in range(repeats)]
    rows = summarize(runs)
    ppo = {
        side: {k: median_of(runs, *keys, k) for k in runs[0]["ppo"]["ours"]}
        for side, keys in (
            ("ours", ("ppo", "ours")),
            ("earlier", ("ppo_earlier", "ours")),
            ("reference", ("ppo", "reference")),
        )
    } if "ppo" in runs[0] else {}  # fmt: skip
    results: dict[str, object] = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "load_average": os.getloadavg(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
        "repeats": repeats,
        "fresh_processes": args.fresh_processes,
        "rows": rows,
        "ppo_shares": ppo,
        "runs": runs,
    }

    print("| case | N | DVSA [unit] | reference [unit] | ratio |")
    print("|---|---|---|---|---|")
    for row in rows:
        fmt = "{:,.3g}" if row["unit"] == "s" else "{:,.0f}"
        print(
            f"| {row['case']} | {row['N']} | {fmt.format(row['ours'])} {row['unit']} | "
            f"{fmt.format(row['reference'])} {row['unit']} | {row['ratio']:.3g} |"
        )
    for side, name in (
        ("ours", "residual PPO (train.py defaults)"),
        ("earlier", "residual PPO (the earlier recipe's task)"),
        ("reference", "Pendulum-v1 PPO"),
    ) if ppo else ():  # fmt: skip
        s = ppo[side]
        print(
            f"\n{name}: {s['decisions_per_s']:,.0f} decisions/s; wall time: env "
            f"{s['env_share']:.0%}, policy {s['policy_share']:.0%}, update {s['update_share']:.0%}",
            end="",
        )
    print(f"\n\nload average (1, 5, 15 min) at the end: {os.getloadavg()}")
    if args.json:
        directory = os.path.dirname(os.path.abspath(args.json))
        with tempfile.NamedTemporaryFile("w", dir=directory, delete=False, suffix=".tmp") as f:
            json.dump(results, f, indent=2, default=str)
        os.replace(f.name, args.json)


if __name__ == "__main__":
    main()
