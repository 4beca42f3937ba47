"""The torque-tracking task for N joints: simulator + scenarios + observation + reward.

This is the batched engine behind both :class:`dvsa_gym.env.DVSATorqueEnv` (N = 1) and
:class:`dvsa_gym.vector_env.DVSATorqueVectorEnv`; it knows nothing of Gymnasium's API. Action
scaling, reward and termination are defined here once and documented in ``docs/env.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dvsa_gym.observation import DEFAULT_PREVIEW_TIMES, ObservationLayout, observe
from dvsa_gym.params import (
    DVSAParams,
    NonIdealities,
    nonidealities_preset,
    preset,
)
from dvsa_gym.scenarios import Scenario, ScenarioBatch, load_scenario, random_scenario
from dvsa_gym.simulator import Simulator

TORQUE_ERROR_SCALE = 1.0
"""tau_s [Nm]: torque error at which the tracking term of the reward saturates at -1."""
EFFORT_WEIGHT = 0.01
"""c_u [-]: weight of the normalized motor effort (u / tau_max)^2 in the reward."""
REFUSAL_WEIGHT = 0.1
"""c_b [-]: penalty for a stiffness request refused under load."""
WORST_STEP_REWARD = -(1.0 + EFFORT_WEIGHT + REFUSAL_WEIGHT)
"""Lower bound of the per-step reward (Eq. R1)."""


@dataclass(frozen=True)
class TaskConfig:
    """Everything that defines the task; saved next to trained models.

    Attributes:
        scenario: a registered scenario name, a JSON path, ``"random"`` (a fresh seeded
            scenario every episode) or a :class:`Scenario`.
        params: a parameter preset name or a :class:`DVSAParams`.
        nonidealities: ``"ideal"``, ``"realistic"``, ``"training"`` or a :class:`NonIdealities`.
        control_period: seconds per env step (the agent's decision period).
        substeps: simulation steps per env step (sim period = control_period / substeps).
        preview_times: reference preview horizons [s], multiples of control_period.
        random_duration: length of ``"random"`` scenarios [s].
    """

    scenario: str | Scenario = "random"
    params: str | DVSAParams = "paper"
    nonidealities: str | NonIdealities = "realistic"
    control_period: float = 1e-4
    substeps: int = 1
    preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES
    random_duration: float = 2.0

    def resolved_params(self) -> DVSAParams:
        return preset(self.params) if isinstance(self.params, str) else self.params

    def resolved_nonidealities(self) -> NonIdealities:
        if isinstance(self.nonidealities, str):
            return nonidealities_preset(self.nonidealities)
        return self.nonidealities


class Task:
    """N torque-tracking episodes stepped together.

    Per step: apply the action (Eq. A1: u = a tau_max, a clipped to [-1, 1]), advance the
    simulator one control period with the scenario's disturbances and contact, compute the
    reward (Eq. R1), termination (|z_1| beyond the deflection limit, or a non-finite state) and
    truncation (end of the scenario).
    """

    def __init__(self, config: TaskConfig, num_envs: int) -> None:
        self.config = config
        self.params = config.resolved_params()
        self.nonidealities = config.resolved_nonidealities()
        self.num_envs = num_envs
        self.layout = ObservationLayout(tuple(config.preview_times))
        dt = config.control_period
        offsets = [0]
        for h in config.preview_times:
            k = round(h / dt)
            if k < 1 or not math.isclose(k * dt, h, rel_tol=1e-6):
                raise ValueError(
                    f"preview_times entry {h!r} s must be a positive multiple of "
                    f"control_period {dt!r} s"
                )
            offsets.append(k)
        self._preview_offsets = np.asarray(offsets, dtype=np.intp)
        self._fixed_scenario: Scenario | None = None
        if isinstance(config.scenario, Scenario):
            self._fixed_scenario = config.scenario
        elif config.scenario != "random":
            self._fixed_scenario = load_scenario(config.scenario)
        if self._fixed_scenario is not None:
            self._fixed_scenario.validate_levels(self.params.num_levels)
        if not (config.random_duration > 0 and math.isfinite(config.random_duration)):
            raise ValueError(f"random_duration must be > 0 s, got {config.random_duration!r}")
        self.sim = Simulator(
            self.params, self.nonidealities, dt, substeps=config.substeps, num_envs=num_envs
        )
        self.scenarios: list[Scenario] = [self._fixed_scenario or _placeholder()] * num_envs
        self.batch = ScenarioBatch(self.scenarios)
        self.step_count = np.zeros(num_envs, dtype=np.int64)
        self.max_steps = np.ones(num_envs, dtype=np.int64)
        self._window_size = 1024 + int(self._preview_offsets[-1])
        self._window = np.zeros((num_envs, self._window_size))
        self._window_motor_disturbance = np.zeros((num_envs, self._window_size))
        self._window_load_disturbance = np.zeros((num_envs, self._window_size))
        self._window_level = np.zeros((num_envs, self._window_size), dtype=np.intp)
        self._window_contact = np.zeros((num_envs, self._window_size), dtype=bool)
        self._offsets = self._preview_offsets[None, :]
        self._reference: np.ndarray | None = None
        self._has_contact_events = True
        self._window_start = np.zeros(num_envs, dtype=np.int64)
        self._rows = np.arange(num_envs)
        self.requested_level = np.zeros(num_envs, dtype=np.intp)

    # ------------------------------------------------------------------ reset
    def reset(self, rngs: Sequence[np.random.Generator], mask: np.ndarray | None = None) -> None:
        """Start new episodes in the rows selected by ``mask`` (all if None); row i draws its
        scenario, parameters and noise from ``rngs[i]`` only."""
        n = self.num_envs
        mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        rows = np.flatnonzero(mask)
        if self._fixed_scenario is None:
            new = [
                random_scenario(rngs[i], self.params.num_levels, self.config.random_duration)
                for i in rows
            ]
            for i, s in zip(rows, new, strict=True):
                self.scenarios[i] = s
            self.batch.set(rows, new)
        initial_level = np.array([s.initial_level for s in self.scenarios], dtype=np.intp)
        initial_contact = np.array([s.initial_contact for s in self.scenarios], dtype=bool)
        self.sim.reset(rngs, initial_level, initial_contact, mask)
        self.step_count[rows] = 0
        dt = self.config.control_period
        self.max_steps[rows] = [max(1, round(self.scenarios[i].duration / dt)) for i in rows]
        self._has_contact_events = any(s.contact for s in self.scenarios)
        self._fill_window(rows, np.zeros(rows.size, dtype=np.int64))
        self.requested_level[rows] = initial_level[rows]
        self._reference = None

    def _fill_window(self, rows: np.ndarray, start: np.ndarray) -> None:
        """Sample the scenario of ``rows`` on the control grid from step ``start`` onwards:
        reference, disturbances, stiffness request and contact, so that each step is a lookup."""
        if rows.size == 0:
            return
        dt = self.config.control_period
        t = (start[:, None] + np.arange(self._window_size)[None, :]) * dt
        self._window[rows] = self.batch.reference_rows(rows, t)
        d_m, d_l, level, contact = self.batch.schedules_rows(rows, t)
        self._window_motor_disturbance[rows] = d_m
        self._window_load_disturbance[rows] = d_l
        self._window_level[rows] = level
        self._window_contact[rows] = contact
        self._window_start[rows] = start

    def _window_offset(self) -> np.ndarray:
        """Index of the current step in each row's window, refilling rows that run out."""
        offset = self.step_count - self._window_start
        stale = offset + self._preview_offsets[-1] >= self._window_size
        if np.count_nonzero(stale):
            rows = np.flatnonzero(stale)
            self._fill_window(rows, self.step_count[rows])
            offset = self.step_count - self._window_start
        return offset

    def torque_reference(self) -> np.ndarray:
        """(N, 1 + P) reference now and at the preview horizons [Nm] (cached per step)."""
        if self._reference is None:
            offset = self._window_offset()
            self._reference = self._window[self._rows[:, None], offset[:, None] + self._offsets]
        return self._reference

    # ------------------------------------------------------------------ step
    def step(
        self, motor_action: np.ndarray, level_request: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one control period; returns (reward, terminated, truncated), each (N,).

        ``motor_action`` (N,) is the normalized command a in [-1, 1] (clipped, Eq. A1),
        ``level_request`` (N,) the stiffness level sent to the mechanism.
        """
        p = self.params
        a = np.minimum(np.maximum(motor_action, -1.0), 1.0)
        command = a * p.motor_torque_limit
        offset = self._window_offset()
        rows = self._rows
        contact = self._window_contact[rows, offset] if self._has_contact_events else None
        self.sim.step(
            command,
            level_request,
            self._window_motor_disturbance[rows, offset],
            self._window_load_disturbance[rows, offset],
            contact,
        )
        self.step_count += 1
        self._reference = None
        offset = self._window_offset()
        self.requested_level = self._window_level[rows, offset]

        # Eq. (R1): r = -min(|tau - tau_ref| / tau_s, 1) - c_u (u / tau_max)^2 - c_b blocked
        # tau_ref is the reference at the instant the torque is measured (end of the period).
        self._torque = self.sim.torque
        error = np.abs(self._torque - self.torque_reference()[:, 0])
        tracking = np.minimum(error * (1.0 / TORQUE_ERROR_SCALE), 1.0)
        effort = EFFORT_WEIGHT * (self.sim.motor_torque * (1.0 / p.motor_torque_limit)) ** 2
        reward = -tracking - effort
        if self.sim.any_blocked:
            reward = reward - REFUSAL_WEIGHT * self.sim.switch_blocked
        terminated = np.abs(self.sim.deflection) > p.deflection_limit
        if not np.isfinite(self.sim.state).all():
            terminated |= ~np.isfinite(self.sim.state).all(axis=1)
        truncated = self.step_count >= self.max_steps
        if np.count_nonzero(terminated):
            # Eq. (R2): a limit violation costs the worst reward for every step left, so ending
            # an episode early can never pay.
            truncated &= ~terminated
            left = np.maximum(self.max_steps - self.step_count, 0)
            reward = np.where(terminated, reward + WORST_STEP_REWARD * left, reward)
        return reward, terminated, truncated

    # ------------------------------------------------------------------ outputs
    def observation(
        self, rngs: Sequence[np.random.Generator], out: np.ndarray | None = None
    ) -> np.ndarray:
        """(N, size) observation: sensor readings, reference with preview, levels."""
        m = self.sim.measure(rngs)
        return observe(
            self.layout,
            self.torque_reference(),
            m,
            self.sim.level,
            self.requested_level,
            self.sim.switch_progress,
            out,
        )

    def info(self) -> dict[str, np.ndarray]:
        """Physical truth in SI units, arrays of shape (N,) (keys documented in docs/env.md)."""
        sim = self.sim
        stiffness = sim.stiffness
        deflection = sim.deflection
        return {
            "time_s": sim.time.copy(),
            "torque": stiffness * deflection,
            "torque_ref": self.torque_reference()[:, 0].copy(),
            "motor_torque": np.array(sim.motor_torque, dtype=float),
            "deflection": deflection,
            "stiffness_level": sim.level.copy(),
            "stiffness": stiffness,
            "switch_blocked": sim.switch_blocked.copy(),
        }

    def scenario_of(self, row: int) -> Scenario:
        return self.scenarios[row]


def _placeholder() -> Scenario:
    """A trivial scenario used before the first reset of a ``"random"`` task."""
    from dvsa_gym.scenarios import ReferenceSegment

    return Scenario(
        name="unset", duration=1.0, reference=(ReferenceSegment(kind="step", t=0.0, value=0.0),)
    )
