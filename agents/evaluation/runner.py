"""Run policies on evaluation cases: episodes on the native vector env.

One :class:`agents.evaluation.suites.EvalCase` runs in one
:class:`dvsa_gym.vector_env.DVSATorqueVectorEnv` whose rows are (policy, seed) pairs: every
policy gets a block of rows, and the block's rows are reset with the case's seeds, so each policy
meets the same noise and the same parameter draws (common random numbers) and all of them
advance in one NumPy call per period. A row is scored up to its first termination or
truncation; what the env does after its autoreset is ignored. A policy sees only the env's
observation (N, 13), never ``info``; the metrics are computed from ``info``'s physical truth.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.evaluation.cases import resolve_scenario
from agents.evaluation.protocol import Policy
from agents.evaluation.records import records_of
from agents.evaluation.suites import APPLICATION_SCENARIO, NOMINAL, STEP_SCENARIOS, EvalCase
from dvsa_gym.scenarios import Scenario
from dvsa_gym.vector_env import DVSATorqueVectorEnv

CONTROL_PERIOD = 1e-4
"""Default control period T [s]: the env's 10 kHz (docs/model.md, D6)."""


@dataclass
class Episode:
    """The recorded truth of one scored episode, samples k = 0 ... K at t_k = k T (sample 0 is
    the state at reset); SI units. Arrays are views into the case's buffers."""

    time: np.ndarray
    """t_k [s]."""
    torque: np.ndarray
    """True joint torque tau_k = K z_1 [Nm] (``info["torque"]``)."""
    torque_ref: np.ndarray
    """Reference r_k [Nm] at the instant the torque is measured (``info["torque_ref"]``)."""
    motor_torque: np.ndarray
    """Motor torque u_k as applied during period k [Nm] (``info["motor_torque"]``; u_0 = 0)."""
    stiffness_level: np.ndarray
    """Level of the flexure (the one being left during a switch)."""
    switch_blocked: np.ndarray
    """True where a stiffness request was refused under load."""
    terminated: bool
    """The episode ended on a limit violation (deflection beyond the limit, non-finite state)."""
    unloads: int | None
    """Times the policy unloaded the joint before a switch (its ``unload_events``), or None
    when the policy does not report it."""


@dataclass
class CaseResult:
    """Episodes of one case: ``episodes[label][i]`` is policy ``label`` with ``case.seeds[i]``."""

    case: EvalCase
    scenario: Scenario
    episodes: dict[str, list[Episode]]
    wall_s: float
    """Seconds the rollout took (all policies together)."""


def run_case(
    case: EvalCase,
    policies: Mapping[str, Policy],
    control_period: float = CONTROL_PERIOD,
    progress: Callable[[float], None] | None = None,
) -> CaseResult:
    """Run every policy on ``case`` for each of its seeds, in one vector env.

    Rows ``p S ... p S + S - 1`` belong to policy p and are reset with ``case.seeds``. Each row
    is recorded until its first termination or truncation.

    Args:
        case: what to run.
        policies: label -> policy; each is ``reset(S)`` first if it has ``reset``.
        control_period: T [s] (the env's step and the policies' period).
        progress: called with the number of episodes completed since the last call (fractions
            while an episode runs).
    """
    scenario = resolve_scenario(case)
    labels = list(policies)
    seeds = list(case.seeds)
    S, P = len(seeds), len(labels)
    if P == 0:
        raise ValueError("run_case needs at least one policy")
    n = P * S
    env = DVSATorqueVectorEnv(
        num_envs=n,
        scenario=scenario,
        params=case.plant,
        nonidealities=case.nonidealities,
        control_period=control_period,
    )
    start = time.perf_counter()
    obs, info = env.reset(seed=seeds * P)
    first_obs = obs.copy()
    blocks = [slice(p * S, (p + 1) * S) for p in range(P)]
    for label in labels:
        if hasattr(policies[label], "reset"):
            policies[label].reset(S)
    states: list[Any] = [None] * P

    steps = max(1, round(scenario.duration / control_period))
    size = steps + 1
    buffers = {
        "time_s": np.empty((size, n)),
        "torque": np.empty((size, n)),
        "torque_ref": np.empty((size, n)),
        "motor_torque": np.empty((size, n), dtype=np.float32),
        "stiffness_level": np.empty((size, n), dtype=np.int8),
        "switch_blocked": np.empty((size, n), dtype=bool),
    }
    for key, buffer in buffers.items():
        buffer[0] = info[key]
    end = np.full(n, -1, dtype=np.int64)
    terminated_rows = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    unloads: list[np.ndarray | None] = [None] * P
    unload_at_end = np.zeros(n, dtype=np.int64)
    episode_start = np.ones(S, dtype=bool)
    not_started = np.zeros(S, dtype=bool)
    motor = np.zeros((n, 1), dtype=np.float32)
    stiffness = np.zeros(n, dtype=np.int64)
    action = {"motor": motor, "stiffness": stiffness}
    report_every = max(1, steps // 200)
    reported = 0.0

    for k in range(1, size):
        for p, label in enumerate(labels):
            block = blocks[p]
            a, states[p] = policies[label].predict(
                obs[block], states[p], episode_start if k == 1 else not_started, True
            )
            motor[block] = np.asarray(a["motor"], dtype=np.float32).reshape(S, 1)
            stiffness[block] = np.asarray(a["stiffness"]).reshape(S)
        obs, _, terminated, truncated, info = env.step(action)
        for key, buffer in buffers.items():
            buffer[k] = info[key]
        ended = (terminated | truncated) & ~done
        if ended.any():
            end[ended] = k
            terminated_rows |= ended & terminated
            done |= ended
            for p, label in enumerate(labels):
                counts = getattr(policies[label], "unload_events", None)
                if counts is not None:
                    rows = np.flatnonzero(ended[blocks[p]])
                    unload_at_end[blocks[p].start + rows] = np.asarray(counts)[rows]
                    unloads[p] = unload_at_end[blocks[p]]
            if done.all():
                break
        if progress is not None and k % report_every == 0:
            completed = np.count_nonzero(done) + np.count_nonzero(~done) * k / steps
            progress(float(completed) - reported)
            reported = float(completed)
        if done.any():
            # Rows whose episode is over keep getting a valid observation (their first one);
            # their actions are discarded and nothing after their end is scored.
            obs = np.where(done[:, None], first_obs, obs)
    if not done.all():
        raise RuntimeError(
            f"case {case.name!r}: the env did not end the episodes after {steps} steps "
            f"({scenario.duration} s at T = {control_period} s)"
        )
    if progress is not None:
        progress(n - reported)
    env.close()
    wall = time.perf_counter() - start

    episodes: dict[str, list[Episode]] = {}
    for p, label in enumerate(labels):
        rows = []
        for i in range(S):
            row = p * S + i
            views = {key: buffer[: end[row] + 1, row] for key, buffer in buffers.items()}
            rows.append(
                Episode(
                    time=views["time_s"],
                    torque=views["torque"],
                    torque_ref=views["torque_ref"],
                    motor_torque=views["motor_torque"],
                    stiffness_level=views["stiffness_level"],
                    switch_blocked=views["switch_blocked"],
                    terminated=bool(terminated_rows[row]),
                    unloads=None if unloads[p] is None else int(unloads[p][i]),
                )
            )
        episodes[label] = rows
    return CaseResult(case=case, scenario=scenario, episodes=episodes, wall_s=wall)


@dataclass
class Trace:
    """What the figures draw of one episode (copies, so the case's buffers can go)."""

    time: np.ndarray
    torque: np.ndarray
    torque_ref: np.ndarray
    motor_torque: np.ndarray
    stiffness_level: np.ndarray

    @classmethod
    def of(cls, episode: Episode) -> Trace:
        return cls(
            episode.time.copy(),
            episode.torque.copy(),
            episode.torque_ref.copy(),
            episode.motor_torque.copy(),
            episode.stiffness_level.copy(),
        )


def figure_cases(cases: Sequence[EvalCase]) -> dict[str, str]:
    """Scenario name -> the case whose first episode the figures draw: for ``step-0`` ...
    ``step-3`` (Fig. 7) and ``paper-application`` (Fig. 8), the first case on the nominal plant,
    preferring ideal non-idealities (the paper's setting)."""
    chosen: dict[str, EvalCase] = {}
    for case in cases:
        name = case.scenario_name
        if name not in (*STEP_SCENARIOS, APPLICATION_SCENARIO) or case.plant != NOMINAL:
            continue
        if case.nonidealities_label == "training":
            continue
        best = chosen.get(name)
        if best is None or (
            best.nonidealities_label != "ideal" and case.nonidealities_label == "ideal"
        ):
            chosen[name] = case
    return {name: case.name for name, case in chosen.items()}


def evaluate(
    policies: Mapping[str, Policy],
    cases: Sequence[EvalCase],
    control_period: float = CONTROL_PERIOD,
    show_progress: bool | None = None,
    keep: Mapping[str, str] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Trace]], list[float]]:
    """Run every case with every policy.

    Args:
        policies: label -> policy.
        cases: the cases; their names must be unique.
        control_period: T [s].
        show_progress: a tqdm bar over episodes (None: only on a terminal).
        keep: scenario name -> case name of the episodes to keep for the figures
            (default :func:`figure_cases`).

    Returns:
        (records, traces, wall times per case [s]); ``traces[scenario][policy]`` is the first
        seed's :class:`Trace` of the kept cases.
    """
    names = [case.name for case in cases]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"case names must be unique, repeated: {repeated}")
    for case in cases:
        resolve_scenario(case, control_period)  # fail before any work on a bad scenario
    keep = figure_cases(cases) if keep is None else keep
    kept_case = {case_name: scenario for scenario, case_name in keep.items()}
    from tqdm.auto import tqdm

    total = sum(len(case.seeds) for case in cases) * len(policies)
    bar = tqdm(
        total=total,
        unit="ep",
        disable=(not show_progress) if show_progress is not None else None,
        bar_format="{l_bar}{bar}| {n:.1f}/{total_fmt} episodes [{elapsed}<{remaining}]{postfix}",
    )
    records: list[dict[str, Any]] = []
    traces: dict[str, dict[str, Trace]] = {}
    walls = []
    try:
        for case in cases:
            bar.set_postfix_str(case.name)
            result = run_case(case, policies, control_period, progress=bar.update)
            walls.append(result.wall_s)
            records += records_of(result)
            if case.name in kept_case:
                traces[kept_case[case.name]] = {
                    label: Trace.of(episodes[0]) for label, episodes in result.episodes.items()
                }
    finally:
        bar.close()
    return records, traces, walls
