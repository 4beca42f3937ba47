"""``DVSA-Torque-v0``: torque control of a Discrete Variable Stiffness Actuator."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from dvsa_gym import kernels
from dvsa_gym.params import DVSAParams, NonIdealities
from dvsa_gym.scenarios import MAX_TORQUE, Scenario
from dvsa_gym.task import MAX_STEPS_PER_EPISODE, TRUTH_KEYS, WORST_STEP_REWARD, Task, TaskConfig


def action_space(num_levels: int) -> spaces.Dict:
    """The hybrid action: normalized motor torque (Box) and stiffness level (Discrete)."""
    return spaces.Dict(
        {
            "motor": spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32),
            "stiffness": spaces.Discrete(num_levels),
        }
    )


def observation_space(task: Task) -> spaces.Box:
    low, high = task.layout.bounds(task.params.num_levels, MAX_TORQUE)
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


ACTION_KEYS = frozenset(("motor", "stiffness"))
"""The keys of the Dict action, no more and no fewer."""


def _numeric(field: str, value: Any) -> np.ndarray:
    """``value`` as an array of real numbers; TypeError naming ``field`` otherwise (strings,
    bools and objects are refused rather than converted)."""
    array = np.asarray(value)
    if array.dtype.kind not in "fiu":
        raise TypeError(
            f"{field} must be numeric (int or float), got {array.dtype} value {value!r}"
        )
    return array


def validate_action(
    action: Any,
    num_envs: int,
    num_levels: int,
    batched: bool = True,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Check a Dict action; returns (motor (N,) float64, level (N,) intp): new arrays, or the
    single env's own (1,) buffers ``out`` (motor, level) filled in place.

    Shapes are exact: ``motor`` (1,) and ``stiffness`` a scalar for the single env
    (``batched=False``), ``motor`` (N, 1) and ``stiffness`` (N,) for the vector env. Motor
    commands outside [-1, 1] are allowed and clipped later (documented, Eq. A1); levels may be
    integers or integral floats.

    Raises:
        TypeError: a non-numeric entry (naming the key).
        ValueError: not a dict, a missing or unknown key, a wrong shape, NaN/inf, or a level outside
            [0, num_levels), naming the key, the value and what is allowed.
    """
    if not isinstance(action, dict):
        raise ValueError(
            "action must be a dict with keys 'motor' (normalized torque) and 'stiffness' "
            f"(level), got {type(action).__name__}: {action!r}"
        )
    if action.keys() != ACTION_KEYS:
        missing = sorted(ACTION_KEYS - action.keys())
        unknown = sorted(map(str, action.keys() - ACTION_KEYS))
        raise ValueError(
            f"action must have exactly the keys ['motor', 'stiffness']; missing {missing}, "
            f"unknown {unknown}"
        )
    motor = _numeric("action['motor']", action["motor"])
    expected = (num_envs, 1) if batched else (1,)
    if motor.shape != expected:
        raise ValueError(f"action['motor'] must have shape {expected}, got {motor.shape}")
    level = action["stiffness"]
    if not batched and (type(level) is int or isinstance(level, np.integer)):
        # the single env's common case: one integer level (what Discrete.sample() returns)
        value = float(motor[0])
        if not math.isfinite(value):
            raise ValueError(f"action['motor'] must be finite, got {motor}")
        if not 0 <= level < num_levels:
            raise ValueError(f"action['stiffness'] must be in [0, {num_levels - 1}], got {level}")
        if out is None:
            return np.array((value,)), np.array((level,), dtype=np.intp)
        out[0][0] = value
        out[1][0] = level
        return out
    motor = np.ascontiguousarray(motor.reshape(num_envs), dtype=np.float64)
    level = _numeric("action['stiffness']", level)
    expected = (num_envs,) if batched else ()
    if level.shape != expected:
        raise ValueError(f"action['stiffness'] must have shape {expected}, got {level.shape}")
    level = level.reshape(num_envs)
    if level.dtype.kind == "f":
        valid = np.isfinite(level) & (level == np.round(level))
        valid &= (level >= 0) & (level < num_levels)
        if not valid.all():
            raise ValueError(
                f"action['stiffness'] must be an integer level in [0, {num_levels - 1}], got "
                f"{level[~valid]}"
            )
    elif level.dtype.kind == "u" or level.dtype.itemsize > np.dtype(np.intp).itemsize:
        if (level >= num_levels).any():
            raise ValueError(
                f"action['stiffness'] must be in [0, {num_levels - 1}], got {level}"
            )
    level = np.ascontiguousarray(level, dtype=np.intp)
    non_finite, out_of_range = kernels.count_invalid_actions(motor, level, num_levels)
    if non_finite:
        raise ValueError(f"action['motor'] must be finite, got {motor}")
    if out_of_range:
        raise ValueError(f"action['stiffness'] must be in [0, {num_levels - 1}], got {level}")
    return motor, level


class DVSATorqueEnv(gym.Env):
    r"""Track a joint-torque reference with a DVSA: motor -> four-branch flexure -> load.

    ## Description
    The two-mass model of Eqs. (M1)-(M3) in ``docs/model.md``: a motor (J_m, B_m) drives,
    through an N = 20 gearbox, a flexure whose stiffness is one of four discrete levels
    (3.61 ... 650.31 Nm/deg), connected to a load (J_l, B_l), optionally in contact with a stiff
    environment (J_e, B_e, K_e). The controlled output is the joint torque
    tau = K (theta_m / N - theta_l). A stiffness change takes 0.1 s and only starts while the
    beam is nearly undeflected; a request under load is refused and reported. Each episode
    follows a scenario (``docs/scenarios.md``): a torque reference, stiffness requests, contact
    and disturbances.

    ## Action Space
    ``Dict({"motor": Box(-1, 1, (1,), float32), "stiffness": Discrete(4)})``. ``motor`` is the
    motor torque command as a fraction of ``motor_torque_limit`` (0.5 Nm): u = a tau_max
    (Eq. A1). Values outside [-1, 1] are clipped; NaN/inf raise ``ValueError``. ``stiffness`` is
    the level sent to the mechanism (0 softest). :class:`dvsa_gym.wrappers.FlattenHybridAction`
    and :class:`dvsa_gym.wrappers.FollowScenarioStiffness` give Box forms for SB3.

    ## Observation Space
    ``Box(13,)`` float32, SI units (Nm, rad, rad/s); all entries are what a real controller
    measures or knows.

    | Num | Observation                              | Min  | Max  |
    |-----|------------------------------------------|------|------|
    | 0   | torque reference now [Nm]                | -Inf | Inf  |
    | 1-4 | torque reference at +1, +2, +5, +20 ms   | -Inf | Inf  |
    | 5   | measured torque [Nm]                     | -Inf | Inf  |
    | 6   | measured deflection z_1 [rad]            | -Inf | Inf  |
    | 7   | measured deflection rate z_2 [rad/s]     | -Inf | Inf  |
    | 8   | motor velocity [rad/s] (motor side)      | -Inf | Inf  |
    | 9   | load velocity [rad/s]                    | -Inf | Inf  |
    | 10  | current stiffness level                  | 0    | 3    |
    | 11  | level requested by the scenario          | 0    | 3    |
    | 12  | switch progress (0 when idle)            | 0    | 1    |

    ## Rewards
    Eq. (R1): r = -min(|tau - tau_ref| / 1 Nm, 1) - 0.01 (u / tau_max)^2 - 0.1 [switch refused],
    so r is in [-1.11, 0] every step. Eq. (R2): a limit violation (termination) adds
    -1.11 for every step left in the scenario, so ending early never pays.

    ## Starting State
    At rest and undeflected at the scenario's initial level and contact state. With
    parameter randomization, J_m, J_l, B_m, B_l and each level's K are drawn per episode from
    ``self.np_random``; ``scenario="random"`` draws a new scenario per episode the same way.

    ## Episode End
    Terminated: |deflection| beyond 11.46 deg (Table 1), the true |joint torque| beyond the
    41.4 Nm rating (``DVSAParams.joint_torque_limit``) or a non-finite state. Truncated: the
    scenario's duration is reached (2 s = 20,000 steps for the default ``"random"`` scenario),
    or the registration's ``max_episode_steps`` (100,000) through Gymnasium's ``TimeLimit``.

    ## Arguments
    ``gymnasium.make("DVSA-Torque-v0", scenario="random", params="paper",
    nonidealities="realistic", control_period=1e-4, substeps=1, preview_times=(...),
    random_duration=2.0, max_steps_per_episode=1_000_000, render_mode=None)``; see
    :class:`dvsa_gym.task.TaskConfig` for each and ``docs/env.md`` for their ranges.
    ``info`` holds the physical truth (SI): ``time_s``, ``torque``, ``torque_ref``,
    ``motor_torque`` (as applied), ``deflection``, ``stiffness_level``, ``stiffness``,
    ``switch_blocked``. ``env.unwrapped.params`` is the :class:`DVSAParams`.

    ## Version History
    * v0: initial release.
    * v0 (dvsa-gym 0.2): every argument and action checked (ranges, exact shapes, numeric
      only, no unknown keys; ``ResetNeeded`` before ``reset()``), finite observation bounds,
      ``max_steps_per_episode``; episodes also terminate on the joint torque rating (before,
      a stiff level could carry up to 7452 Nm); registered with ``max_episode_steps=100_000``
      (the 10 s ``paper-application`` at 10 kHz; Gymnasium's ``TimeLimit``); the Box form
      ``DVSA-TorqueContinuous-v0`` is registered beside it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Scenario = "random",
        params: str | DVSAParams = "paper",
        nonidealities: str | NonIdealities = "realistic",
        control_period: float = 1e-4,
        substeps: int = 1,
        preview_times: tuple[float, ...] | None = None,
        random_duration: float = 2.0,
        max_steps_per_episode: int = MAX_STEPS_PER_EPISODE,
        render_mode: str | None = None,
    ) -> None:
        self.config = TaskConfig.from_env_kwargs(
            scenario=scenario,
            params=params,
            nonidealities=nonidealities,
            control_period=control_period,
            substeps=substeps,
            preview_times=preview_times,
            random_duration=random_duration,
            max_steps_per_episode=max_steps_per_episode,
        )
        self.task = Task(self.config, num_envs=1)
        self.params: DVSAParams = self.task.params
        self._num_levels = self.params.num_levels
        self._observation_size = self.task.layout.size
        self._action_buffers = (np.zeros(1), np.zeros(1, dtype=np.intp))
        """(motor, level) (1,) arrays that validate_action fills for each step."""
        self._truth_buffer = np.empty((len(TRUTH_KEYS), 1))
        self.action_space = action_space(self.params.num_levels)
        self.observation_space = observation_space(self.task)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.reward_range = (WORST_STEP_REWARD * 1e9, 0.0)
        self._history: list[tuple[float, float, float, int]] = []
        self._rngs: list[np.random.Generator] | None = None

    @property
    def scenario(self) -> Scenario:
        """The scenario of the current episode."""
        return self.task.scenario_of(0)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._rngs = [self.np_random]
        self.task.reset(self._rngs)
        self._history.clear()
        obs = self._observe()
        info = self._info()
        self._record(info)
        return obs, info

    def step(self, action: dict[str, Any]) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._rngs is None:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        motor, level = validate_action(
            action, 1, self._num_levels, batched=False, out=self._action_buffers
        )
        out = np.empty((1, self._observation_size), dtype=np.float32)  # a fresh observation
        truth = self._truth_buffer  # read into Python scalars by _info
        # step, observation and truth in one compiled call (Task.step_observe)
        reward, terminated, truncated = self.task.step_observe(motor, level, self._rngs, out, truth)
        obs = out[0]
        info = self._info(truth)
        if self.render_mode is not None:
            self._record(info)
        return obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def _observe(self) -> np.ndarray:
        """A fresh (size,) float32 observation, written by the compiled kernel directly."""
        out = np.empty((1, self._observation_size), dtype=np.float32)
        return self.task.observation(self._rngs, out)[0]

    def _info(self, truth: np.ndarray | None = None) -> dict[str, Any]:
        """``Task.info()`` of the one row, as Python scalars (from ``truth``, ``Task.truth()``'s
        (6, 1) array, if given)."""
        truth = (self.task.truth() if truth is None else truth)[:, 0].tolist()
        torque, deflection, stiffness, time_s, torque_ref, motor_torque = truth
        sim = self.task.sim
        return {
            "time_s": time_s,
            "torque": torque,
            "torque_ref": torque_ref,
            "motor_torque": motor_torque,
            "deflection": deflection,
            "stiffness_level": int(sim.level[0]),
            "stiffness": stiffness,
            "switch_blocked": bool(sim.switch_blocked[0]),
        }

    def _record(self, info: dict[str, Any]) -> None:
        if self.render_mode is not None:
            self._history.append(
                (info["time_s"], info["torque"], info["torque_ref"], info["stiffness_level"])
            )

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from dvsa_gym.render import render_history

        return render_history(self._history, self.params.num_levels)
