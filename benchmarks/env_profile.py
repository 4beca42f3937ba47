"""Where the time goes (the README's "Speed" notes): ``cProfile`` of the native vector env's long
run at N = 4096 with random actions, with the rows reset per step, and of the training envs of
``train.py``'s defaults (four sensor-preset blocks of the residual task on ``arc``).

    python benchmarks/env_profile.py      # ~10 s; profiled, so slower than env_speed.py's rates

It ends with timings, not profiled: the training envs' decisions/s plain and with
``--reward-baseline`` (Eq. RL10), one frontier refill of the scenario windows at N = 4096, and
the fused step kernel at N = 4096 on one thread and on numba's threads, the parts of the long
run's step timed around their calls, the fused kernel against its three passes, the compiled
restarts against the general reset, the realistic preset's parts (and its noise refills off),
and the env at N = 512 ... 4096 on the serial and on the threaded kernels.

The rates themselves come from ``benchmarks/env_speed.py``; this prints the top functions by own
time, with their own and cumulative time per (vector) step.
"""

from __future__ import annotations

import cProfile
import math
import pstats
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # train.py, agents, dvsa_gym

import dvsa_gym  # noqa: E402, F401  (registers the ids)

STEPS = 3000
TOP = 8


def _print_top(profile: cProfile.Profile, steps: int) -> None:
    stats = pstats.Stats(profile)
    rows = sorted(stats.stats.items(), key=lambda item: item[1][2], reverse=True)[:TOP]  # type: ignore[attr-defined]
    for (path, line, name), (calls, _, own, cumulative, _) in rows:
        parts = path.rsplit("/", 2)  # a built-in has no folder ("~")
        where = f"{'/'.join(parts[-2:])}:{line}({name})" if len(parts) > 1 else f"{path}({name})"
        print(
            f"  own {1e3 * own / steps:6.3f}, cumulative {1e3 * cumulative / steps:6.3f} ms per "
            f"step   {calls:6d} calls   {where}"
        )


def _random_action_env(num_envs: int, **kwargs) -> tuple[gym.vector.VectorEnv, list]:
    """The native vector env (``kwargs`` to ``gym.make_vec``) reset with seed 0, 16 pre-sampled
    random actions, and 5 warm-up steps taken (numba's compilation or cache load is not timed)."""
    env = gym.make_vec(
        "DVSA-Torque-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    env.action_space.seed(0)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(16)]
    for i in range(5):
        env.step(actions[i])
    return env, actions


def vector_long(num_envs: int = 4096) -> None:
    env, actions = _random_action_env(num_envs)
    resets = []
    profile = cProfile.Profile()
    profile.enable()
    for i in range(STEPS):
        _, _, terminated, truncated, _ = env.step(actions[i % 16])
        resets.append(int(np.count_nonzero(terminated | truncated)))
    profile.disable()
    resets = np.asarray(resets)
    print(
        f"native vector env, N = {num_envs}, {STEPS} steps of random actions: "
        f"{resets.mean():.2f} rows end per step, {np.mean(resets > 0):.0%} of steps end one or more"
    )
    _print_top(profile, STEPS)


def training_envs() -> None:
    from agents.residual.vec_env import training_vec_env
    from train import DEFAULTS, residual_config

    env = training_vec_env(residual_config(dict(DEFAULTS)), DEFAULTS["n_envs"], seed=0)
    env.reset()
    action = np.zeros((env.num_envs, 1), dtype=np.float32)
    for _ in range(100):
        env.step(action)
    profile = cProfile.Profile()
    profile.enable()
    for _ in range(STEPS):
        env.step(action)
    profile.disable()
    print(f"train.py's training envs (defaults, {env.num_envs} rows), {STEPS} vector steps:")
    _print_top(profile, STEPS)


def training_env_rate(steps: int = 3000) -> None:
    """Decisions/s of train.py's training envs with zero actions, plain and with Eq. (RL10)'s
    base-alone shadow (``--reward-baseline``), best of 3 each, not profiled."""
    import time

    from agents.residual.vec_env import training_vec_env
    from train import DEFAULTS, residual_config

    config = residual_config(dict(DEFAULTS))
    for baseline in (False, True):
        env = training_vec_env(config, DEFAULTS["n_envs"], seed=0, reward_baseline=baseline)
        env.reset()
        action = np.zeros((env.num_envs, 1), dtype=np.float32)
        for _ in range(200):
            env.step(action)
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(steps):
                env.step(action)
            best = min(best, time.perf_counter() - t0)
        label = "with --reward-baseline" if baseline else "plain"
        print(f"train.py's training envs, {label}: {steps * env.num_envs / best:,.0f} decisions/s")


def _best_seconds(call, repeat: int) -> float:
    """Seconds per call of ``call``: the best of 5 runs of ``repeat`` calls."""
    import time

    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeat):
            call()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best


def window_refill(num_envs: int = 4096, repeat: int = 10) -> None:
    """One frontier refill of every row (FILL_CHUNK columns), timed alone, best of 5 x
    ``repeat``: the reference (with the preview beyond) and the schedules, per refill and per
    sample."""

    from dvsa_gym.task import FILL_CHUNK

    env = gym.make_vec("DVSA-Torque-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    task = env.unwrapped.task
    batch, rows, preview, start = task.batch, task._rows, task._preview_columns, 448
    calls = {
        "reference": lambda: batch.reference_into(
            rows, start + preview, task._window_start, 1e-4, task._window,
            start + FILL_CHUNK + preview,
        ),
        "schedules": lambda: batch.schedules_into(
            rows, start, task._window_start, 1e-4, task._windows[1:], start + FILL_CHUNK
        ),
    }  # fmt: skip
    for name, call in calls.items():
        best = _best_seconds(call, repeat)
        per_sample = 1e9 * best / (num_envs * FILL_CHUNK)
        print(f"window refill, N = {num_envs}, {FILL_CHUNK} columns: {name} {1e3 * best:.2f} ms "
              f"({per_sample:.1f} ns per sample)")  # fmt: skip


def fused_step(num_envs: int = 4096, repeat: int = 1000) -> None:
    """The fused step kernel (step, observation and truth of every row, one compiled call) on
    one thread and on every numba thread (docs/env.md, "Threads"), best of 5 x ``repeat``, with
    no refill, reset or noise draw in between: the kernel's own cost per step."""

    import numba

    from dvsa_gym import kernels
    from dvsa_gym.env import validate_action
    from dvsa_gym.task import TRUTH_KEYS

    env = gym.make_vec("DVSA-Torque-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    env.action_space.seed(0)
    env.reset(seed=0)
    task, sim = env.unwrapped.task, env.unwrapped.task.sim
    motor, level = validate_action(env.action_space.sample(), num_envs, sim.params.num_levels)
    arguments = (
        motor, level, task._column(), task._episodes(), task._windows, task._has_contact_events,
        task._deflection_limit, task._joint_torque_limit, task._reward_weights,
        np.empty(num_envs), np.empty(num_envs, dtype=bool), np.empty(num_envs, dtype=bool),
        task._none_frozen, np.empty((num_envs, task.layout.size), dtype=np.float32),
        task._preview_offsets, task._reference_columns, task._entry_columns,
        np.empty((len(TRUTH_KEYS), num_envs)), sim._joints(), sim._noise(), sim._tables(),
        sim._constants,
    )  # fmt: skip
    threads = numba.get_num_threads()
    calls = {
        "serial kernel": lambda: kernels.step_observe_episodes(*arguments),
        f"threaded kernel, {threads} threads": lambda: kernels.step_observe_episodes_parallel(
            *arguments, kernels.parallel_tiles(num_envs)
        ),
    }
    for name, call in calls.items():
        call()
        best = _best_seconds(call, repeat)
        print(f"fused step, N = {num_envs}, {name}: {1e6 * best:.0f} us per step")


def timed_parts(num_envs: int = 4096, steps: int = 3000) -> None:
    """The native vector env's long run with random actions, each part of its step timed
    around its call (not profiled, so the parts cost what they cost in the run): the fused
    kernel, the restarting rows' resets, the noise refills, the window-frontier refills and
    ``info``, in µs per step over ``steps`` steps from the first reset."""
    import time

    env, actions = _random_action_env(num_envs)
    task = env.unwrapped.task
    seconds: dict[str, float] = {}

    def timed(owner: object, name: str, label: str) -> None:
        call = getattr(owner, name)

        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            out = call(*args, **kwargs)
            seconds[label] = seconds.get(label, 0.0) + time.perf_counter() - t0
            return out

        setattr(owner, name, wrapper)  # on the instance: the class is left alone

    for owner, name, label in (
        (env, "step", "whole step"),
        (task, "_step_observe_kernel", "fused kernel"),
        (task, "reset", "resets"),
        (task.sim, "_refill_noise", "noise"),
        (task, "_advance_frontier", "frontier refills"),
        (task, "info", "info"),
    ):
        timed(owner, name, label)
    for i in range(steps):
        env.step(actions[i % 16])
    parts = ", ".join(f"{label} {1e6 * s / steps:.0f}" for label, s in seconds.items())
    print(f"native vector env, N = {num_envs}, {steps} steps, us per step: {parts}")


def kernel_parts(num_envs: int = 4096, rounds: int = 8, steps: int = 250) -> None:
    """The fused kernel's passes in the long run, in one process: rounds of ``steps`` steps
    alternate between the fused kernel and the three split kernels that give its numbers
    (:func:`~dvsa_gym.kernels.step_episodes_parallel` = physics and reward,
    :func:`~dvsa_gym.kernels.observe_episodes_parallel` = sensors and observation,
    :func:`~dvsa_gym.kernels.episode_truth` = the truth, serial), each timed around its call,
    so that both see the same resets and refills; the first round of each is not counted. In
    µs per step."""
    import time

    from dvsa_gym import kernels

    env, actions = _random_action_env(num_envs)
    task = env.unwrapped.task
    fused = task._step_observe_kernel
    seconds = dict.fromkeys(("fused", "step", "observe", "truth"), 0.0)

    def timed(label, call, *arguments):
        t0 = time.perf_counter()
        out = call(*arguments)
        seconds[label] += time.perf_counter() - t0
        return out

    def split(*a):  # the arguments of step_observe_episodes_parallel, in its order
        (motor, level, column, episodes, windows, contact_events, deflection_limit,
         torque_limit, weights, reward, terminated, truncated, frozen, obs, offsets,
         reference_columns, entry_columns, truth, joints, noise, tables, constants, tiles) = a
        timed("step", kernels.step_episodes_parallel, motor, level, column, episodes, windows,
              contact_events, deflection_limit, torque_limit, weights, reward, terminated,
              truncated, frozen, joints, tables, constants, tiles)
        exhausted = timed("observe", kernels.observe_episodes_parallel, obs, column + 1,
                          episodes[3], windows[0], offsets, reference_columns, entry_columns,
                          joints, noise, tables, constants, tiles)
        timed("truth", kernels.episode_truth, truth, column + 1, windows[0], joints, tables,
              constants)
        return exhausted  # fmt: skip

    task._step_observe_kernel = split  # on the instance: the class is left alone
    if not kernels.threaded(num_envs):
        print(f"kernel parts: N = {num_envs} runs the serial kernels, not timed")
        return
    taken = 0
    for round_ in range(rounds):
        for kernel in (lambda *a: timed("fused", fused, *a), split):
            task._step_observe_kernel = kernel
            for _ in range(steps):
                env.step(actions[taken % 16])
                taken += 1
        if round_ == 0:
            seconds = dict.fromkeys(seconds, 0.0)
    counted = (rounds - 1) * steps
    parts = ", ".join(f"{label} {1e6 * s / counted:.0f}" for label, s in seconds.items())
    print(f"fused kernel and its passes, N = {num_envs}, us per step: {parts}")


def _alternating(envs: dict[str, tuple], rounds: int = 13, steps: int = 300) -> str:
    """µs per step of each of ``envs`` (label -> (env, actions)), in one process: ``rounds``
    rounds of ``steps`` steps of each in turn (the first round not counted), so that the VM's
    drift in speed hits all of them alike."""
    import time

    seconds = dict.fromkeys(envs, 0.0)
    for round_ in range(rounds):
        for label, (env, actions) in envs.items():
            t0 = time.perf_counter()
            for i in range(steps):
                env.step(actions[i % 16])
            if round_:
                seconds[label] += time.perf_counter() - t0
    counted = (rounds - 1) * steps
    return ", ".join(f"{label} {1e6 * s / counted:.0f}" for label, s in seconds.items())


def restart_paths(num_envs: int = 4096) -> None:
    """The long run with the autoresets as one compiled call (``Task._restart``) against the
    general reset (the same numbers, a test says), two envs in one process."""
    envs = {label: _random_action_env(num_envs) for label in ("compiled restarts", "general")}
    envs["general"][0].unwrapped.task._restarts_compiled = lambda rngs, rows: False
    print(f"restarts, N = {num_envs}, us per step: {_alternating(envs)}")


def realistic_parts(num_envs: int = 4096) -> None:
    """The long run with the ``realistic`` preset and with parts of it turned off (sensor
    noise; noise and quantization; friction) and ``ideal``, five envs in one process; and the
    realistic run with its noise refills off (a stale ring: wrong numbers, the same reads),
    the most that a cheaper draw could save."""
    import dataclasses

    from dvsa_gym.params import NonIdealities

    realistic = NonIdealities.realistic()
    quiet = {"deflection_noise_std": 0.0, "velocity_noise_std": 0.0}
    variants = {
        "realistic": realistic,
        "no noise": dataclasses.replace(realistic, **quiet),
        "no noise, no quantization": dataclasses.replace(
            realistic, deflection_resolution=0.0, **quiet
        ),
        "no friction": dataclasses.replace(realistic, coulomb_friction=0.0),
        "ideal": NonIdealities.ideal(),
    }
    envs = {k: _random_action_env(num_envs, nonidealities=v) for k, v in variants.items()}
    print(f"preset parts, N = {num_envs}, us per step: {_alternating(envs)}")
    for env, _ in envs.values():
        env.close()
    envs = {label: _random_action_env(num_envs) for label in ("realistic", "no noise refills")}
    envs["no noise refills"][0].unwrapped.task.sim._refill_noise = lambda rngs: None
    print(f"noise refills, N = {num_envs}, us per step: {_alternating(envs)}")


def thread_threshold(sizes: tuple[int, ...] = (512, 1024, 2048, 4096)) -> None:
    """The native vector env's steps/s with random actions at each N, on the serial kernels and
    on the threaded ones (``kernels.PARALLEL_MIN_ROWS`` forced either way): where the threads
    start to pay (docs/env.md, "Threads"). One process, so compare within a line."""
    import time

    from dvsa_gym import kernels

    default = kernels.PARALLEL_MIN_ROWS
    for num_envs in sizes:
        rates = {}
        for label, threshold in (("serial", 1 << 30), ("threads", 1)):
            kernels.PARALLEL_MIN_ROWS = threshold  # read when the env is built
            env = gym.make_vec(
                "DVSA-Torque-v0", num_envs=num_envs, vectorization_mode="vector_entry_point"
            )
            env.action_space.seed(0)
            env.reset(seed=0)
            actions = [env.action_space.sample() for _ in range(16)]
            for i in range(50):
                env.step(actions[i % 16])
            steps = max(2000, 4_000_000 // num_envs)
            t0 = time.perf_counter()
            for i in range(steps):
                env.step(actions[i % 16])
            rates[label] = steps * num_envs / (time.perf_counter() - t0)
            env.close()
        kernels.PARALLEL_MIN_ROWS = default
        print(
            f"N = {num_envs}: serial {rates['serial'] / 1e6:.2f}M, threads "
            f"{rates['threads'] / 1e6:.2f}M env-steps/s (default: "
            f"{'threads' if num_envs >= default else 'serial'})"
        )


if __name__ == "__main__":
    vector_long()
    training_envs()
    training_env_rate()
    window_refill()
    fused_step()
    timed_parts()
    kernel_parts()
    restart_paths()
    realistic_parts()
    thread_threshold()
