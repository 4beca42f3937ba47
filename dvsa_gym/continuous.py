"""``DVSA-TorqueContinuous-v0``: the raw torque task with a plain Box action.

The same task as ``DVSA-Torque-v0`` (one engine, :class:`dvsa_gym.task.Task`), with the motor
command as the whole action and the stiffness level sent to the mechanism taken from the
scenario's request, as :class:`dvsa_gym.wrappers.FollowScenarioStiffness` does. It exists so that
Box-only trainers (CleanRL's continuous-action scripts, stable-baselines3, rl-zoo3) run on
``gymnasium.make("dvsa_gym:DVSA-TorqueContinuous-v0")`` with no code.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from dvsa_gym.env import DVSATorqueEnv
from dvsa_gym.vector_env import DVSATorqueVectorEnv


def motor_action_space() -> spaces.Box:
    """The Box action: the normalized motor command a of Eq. (A1)."""
    return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


def _motor_command(action: Any, num_envs: int, batched: bool) -> np.ndarray:
    """The motor command of a Box action, shape (1,) (single) or (N, 1) (vector), as the Dict
    action's ``motor`` entry; TypeError for a non-numeric action, ValueError for a wrong shape
    or a non-finite entry."""
    motor = np.asarray(action)
    if motor.dtype.kind not in "fiu":
        raise TypeError(f"action must be numeric (int or float), got {motor.dtype} {action!r}")
    motor = motor.astype(np.float64)
    expected = (num_envs, 1) if batched else (1,)
    if motor.shape != expected:
        raise ValueError(f"action must have shape {expected} [motor command], got {motor.shape}")
    if not np.isfinite(motor).all():
        raise ValueError(f"action must be finite, got {motor.reshape(-1)}")
    return motor


class DVSATorqueContinuousEnv(DVSATorqueEnv):
    r"""Track a joint-torque reference with a DVSA through a Box action (the motor command).

    ## Description
    ``DVSA-Torque-v0``'s task (:class:`dvsa_gym.env.DVSATorqueEnv`: physics, scenarios,
    observation, reward and episode end are the same), with the stiffness level left to the
    scenario: each step sends the level the scenario requests (observation entry 11) to the
    mechanism, which refuses a request made under load as in the raw env.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: the motor command a as a fraction of ``motor_torque_limit``
    (0.5 Nm), u = a tau_max (Eq. A1). Values outside [-1, 1] are clipped; NaN/inf or a wrong
    shape raise ``ValueError``.

    ## Observation Space
    ``Box(13,)`` float32, as ``DVSA-Torque-v0`` (table in ``docs/env.md``).

    ## Rewards
    As ``DVSA-Torque-v0``: Eq. (R1) every step, in [-1.11, 0]; Eq. (R2) on termination.

    ## Starting State
    As ``DVSA-Torque-v0``.

    ## Episode End
    As ``DVSA-Torque-v0``: terminated at the deflection limit, truncated at the scenario's end
    (2 s = 20,000 steps for the default ``"random"`` scenario); the registration's
    ``max_episode_steps`` (100,000, the 10 s ``paper-application`` at 10 kHz) adds Gymnasium's
    ``TimeLimit``, which never ends a registered scenario early at the default control period.

    ## Arguments
    As ``DVSA-Torque-v0``: ``scenario``, ``params``, ``nonidealities``, ``control_period``,
    ``substeps``, ``preview_times``, ``random_duration``, ``render_mode``.

    ## Version History
    * v0: initial release (dvsa-gym 0.2).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.action_space = motor_action_space()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        motor = _motor_command(action, 1, batched=False)
        return super().step({"motor": motor, "stiffness": int(self.task.requested_level[0])})


class DVSATorqueContinuousVectorEnv(DVSATorqueVectorEnv):
    """N copies of ``DVSA-TorqueContinuous-v0`` in one compiled call per step.

    Reached with ``gymnasium.make_vec("DVSA-TorqueContinuous-v0", num_envs=N)``. Actions are
    (N, 1) float32 motor commands; everything else is :class:`DVSATorqueVectorEnv`'s.
    """

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        super().__init__(num_envs=num_envs, **kwargs)
        self.single_action_space = motor_action_space()
        self.action_space = batch_space(self.single_action_space, num_envs)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        motor = _motor_command(actions, self.num_envs, batched=True)
        return super().step({"motor": motor, "stiffness": self.task.requested_level.copy()})
