"""Batched DVSA simulator: the two-mass dynamics, the stiffness-switch mechanism and the
non-idealities, stepped for N joints at once. No Gymnasium here: the single env, the vector env
and controllers on the bare model all use this class.

Order of operations in one control period (docs/model.md, "One control period"):

1. the stiffness request is accepted (starts a 0.1 s switch) only when the joint is idle at
   another level and |z_1| < ``switch_deflection_threshold``; otherwise it is refused and
   reported in ``switch_blocked``; requests during a switch are ignored until it ends;
2. the motor command passes the one-period actuation delay (if on);
3. ``substeps`` inner ZOH steps (Eq. M4) with the motor torque limited to the torque-speed
   envelope (Eq. M8, if on) and Coulomb friction (Eq. M9, if on) re-evaluated each inner step;
4. the sensors are read (Eq. M10): deflection with noise and quantization, torque computed from
   it with the *nominal* stiffness (the controller cannot know the true K), velocities with noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dvsa_gym import dynamics
from dvsa_gym.dynamics import TH_L, TH_M, W_L, W_M
from dvsa_gym.params import DVSAParams, NonIdealities, randomized


@dataclass
class Measurement:
    """What the sensors report, arrays of shape (N,), SI units."""

    torque: np.ndarray
    """Measured joint torque [Nm]: nominal K of the current stage times measured deflection."""
    deflection: np.ndarray
    """Measured z_1 [rad] (encoder pair, noise and quantization)."""
    deflection_rate: np.ndarray
    """Measured z_2 = w_m/N - w_l [rad/s] from the measured velocities."""
    motor_velocity: np.ndarray
    """Measured w_m [rad/s] (motor side of the gearbox)."""
    load_velocity: np.ndarray
    """Measured w_l [rad/s]."""


class Simulator:
    """N DVSA joints stepped together with one NumPy call per operation.

    Args:
        params: nominal parameters (what a model-based controller is told).
        nonidealities: switchable hardware effects.
        control_period: seconds between commands (one ``step``).
        substeps: inner ZOH steps per control period (the simulation period is
            ``control_period / substeps``).
        num_envs: N, the leading axis of every array.
    """

    def __init__(
        self,
        params: DVSAParams,
        nonidealities: NonIdealities,
        control_period: float,
        substeps: int = 1,
        num_envs: int = 1,
    ) -> None:
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be an int >= 1, got {substeps!r}")
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if not (np.isfinite(control_period) and 0 < control_period <= 0.01):
            raise ValueError(f"control_period must be in (0, 0.01] s, got {control_period!r}")
        self.params = params
        self.nonidealities = nonidealities
        self.control_period = float(control_period)
        self.substeps = substeps
        self.sim_period = self.control_period / substeps
        self.num_envs = num_envs
        n = num_envs
        self._nominal = dynamics.discretize(params, self.sim_period)
        self.nominal_stage_stiffness = self._nominal.stiffness
        self.true_params: list[DVSAParams] = [params] * n
        self._G = np.concatenate([self._nominal.A_d, self._nominal.B_d], axis=-1)[None]
        self._cached_transition: np.ndarray | None = None
        self._any_switching = False
        self._any_blocked = False
        self._noise_left = np.zeros(n, dtype=np.intp)
        self._noise_block = np.zeros((n, self._NOISE_BLOCK, 3))
        self._K = self._nominal.stiffness[None]
        self._table_row = np.zeros(n, dtype=np.intp)
        self.state = np.zeros((n, dynamics.STATE_DIM))
        self.level = np.zeros(n, dtype=np.intp)
        self.target = np.zeros(n, dtype=np.intp)
        self.switch_elapsed = np.zeros(n)
        self.contact = np.zeros(n, dtype=bool)
        self.contact_angle = np.zeros(n)
        self.pending_command = np.zeros(n)
        self.motor_torque = np.zeros(n)
        self.switch_blocked = np.zeros(n, dtype=bool)
        self.time = np.zeros(n)
        self._rows = np.arange(n)

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        rngs: Sequence[np.random.Generator],
        initial_level: np.ndarray | int = 0,
        initial_contact: np.ndarray | bool = False,
        mask: np.ndarray | None = None,
    ) -> None:
        """Put the joints selected by ``mask`` (all if None) at rest, undeflected.

        ``rngs`` holds one Generator per joint (row i draws only from ``rngs[i]``, so N joints
        equal N single joints seeded alike). With ``param_randomization`` > 0 each selected
        joint draws new true parameters (J_m, J_l, B_m, B_l and each level's K times
        U(1 - f, 1 + f)).
        """
        n = self.num_envs
        mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        level = np.broadcast_to(np.asarray(initial_level, dtype=np.intp), (n,))
        if np.any((level < 0) | (level >= self.params.num_levels)):
            raise ValueError(
                f"initial_level must be in [0, {self.params.num_levels - 1}], got {level[mask]}"
            )
        self.state[mask] = 0.0
        self.level[mask] = level[mask]
        self.target[mask] = level[mask]
        self.switch_elapsed[mask] = 0.0
        self.contact[mask] = np.broadcast_to(np.asarray(initial_contact, dtype=bool), (n,))[mask]
        self.contact_angle[mask] = 0.0
        self.pending_command[mask] = 0.0
        self.motor_torque[mask] = 0.0
        self.switch_blocked[mask] = False
        self._any_blocked = bool(self.switch_blocked.any())
        self.time[mask] = 0.0
        self._any_switching = bool(self.switching.any())
        self._cached_transition = None
        self._noise_left[mask] = 0
        fraction = self.nonidealities.param_randomization
        if fraction > 0.0:
            self._randomize(rngs, np.flatnonzero(mask), fraction)

    def _randomize(
        self, rngs: Sequence[np.random.Generator], rows: np.ndarray, fraction: float
    ) -> None:
        if self._G.shape[0] == 1:  # switch from the shared table to one table per joint
            n = self.num_envs
            self._G = np.repeat(self._G, n, axis=0)
            self._K = np.repeat(self._K, n, axis=0)
            self._table_row = np.arange(n)
        drawn = [randomized(self.params, fraction, rngs[i]) for i in rows]
        K = np.stack([dynamics.stage_stiffness(p) for p in drawn])
        A = np.empty((len(rows), 2, K.shape[1], 4, 4))
        B = np.empty((len(rows), 2, K.shape[1], 4, 3))
        for i, p in enumerate(drawn):
            A[i], B[i] = dynamics.continuous_matrices(
                p, np.broadcast_to(K[i], (2, K.shape[1])), np.array([False, True])[:, None]
            )
        A_d, B_d = dynamics.zoh(A, B, self.sim_period)
        self._G[rows] = np.concatenate([A_d, B_d], axis=-1)
        self._K[rows] = K
        for i, p in zip(rows, drawn, strict=True):
            self.true_params[i] = p

    # ------------------------------------------------------------------ queries
    def _stage(self) -> np.ndarray:
        if not self._any_switching:
            return self.level
        p = self.params
        S = p.switch_stages
        stage = np.minimum((self.switch_elapsed / p.switch_duration * S).astype(np.intp), S - 1)
        return dynamics.stage_index(self.level, self.target, stage, p.num_levels, S)

    @property
    def _stage_idx(self) -> np.ndarray:
        return self._stage()

    @property
    def stiffness(self) -> np.ndarray:
        """True K of each joint now [Nm/rad] (during a switch: the current stage)."""
        return self._K[self._table_row, self._stage()]

    @property
    def nominal_stiffness(self) -> np.ndarray:
        """Nominal K of the current stage [Nm/rad] (what the controller and sensor assume)."""
        return self.nominal_stage_stiffness[self._stage()]

    @property
    def deflection(self) -> np.ndarray:
        """True z_1 [rad]."""
        return dynamics.deflection(self.state, self.params.gear_ratio)

    @property
    def torque(self) -> np.ndarray:
        """True joint torque tau = K z_1 [Nm], Eq. (M3)."""
        return self.stiffness * self.deflection

    @property
    def switching(self) -> np.ndarray:
        """True while a stiffness switch is in progress."""
        return self.level != self.target

    @property
    def switch_progress(self) -> np.ndarray:
        """Fraction of the current switch done, in [0, 1); 0 when idle."""
        return np.where(self.switching, self.switch_elapsed / self.params.switch_duration, 0.0)

    @property
    def any_blocked(self) -> bool:
        """True when some joint's request was refused in the last step."""
        return self._any_blocked

    @property
    def over_deflection_limit(self) -> np.ndarray:
        """|z_1| beyond the mechanical deflection limit (Table 1: 11.46 deg)."""
        return np.abs(self.deflection) > self.params.deflection_limit

    # ------------------------------------------------------------------ step
    def step(
        self,
        motor_command: np.ndarray,
        level_request: np.ndarray,
        motor_disturbance: np.ndarray | float = 0.0,
        load_disturbance: np.ndarray | float = 0.0,
        contact: np.ndarray | bool | None = None,
    ) -> None:
        """Advance one control period.

        Args:
            motor_command: commanded motor torque u [Nm] (motor side), shape (N,).
            level_request: requested stiffness level, ints in [0, num_levels), shape (N,).
            motor_disturbance: d_m [Nm] on the motor side, held over the period.
            load_disturbance: d_l [Nm] on the load side, held over the period.
            contact: environment contact on/off; None keeps the current state. At contact
                onset the environment's rest angle th_c is the load angle at that instant.
        """
        p, ni = self.params, self.nonidealities
        n = self.num_envs
        if contact is not None:
            contact = np.broadcast_to(np.asarray(contact, dtype=bool), (n,))
            onset = contact & ~self.contact
            if onset.any():
                self.contact_angle = np.where(onset, self.state[:, TH_L], self.contact_angle)
            if (contact != self.contact).any():
                self._cached_transition = None
            self.contact = contact.copy()

        # 1. stiffness switch mechanism (D5)
        if self._any_switching:
            wants = (self.level == self.target) & (level_request != self.level)
        else:
            wants = level_request != self.level
        if np.count_nonzero(wants):
            free = np.abs(self.deflection) < p.switch_deflection_threshold
            start = wants & free
            self.target = np.where(start, level_request, self.target)
            self.switch_elapsed = np.where(start, 0.0, self.switch_elapsed)
            self.switch_blocked = wants & ~free
            self._any_blocked = bool(np.count_nonzero(self.switch_blocked))
            if np.count_nonzero(start):
                self._any_switching = True
                self._cached_transition = None
        elif self._any_blocked:
            self.switch_blocked = np.zeros(n, dtype=bool)
            self._any_blocked = False

        # 2. actuation delay
        if ni.actuation_delay:
            command, self.pending_command = (
                self.pending_command,
                np.asarray(motor_command, dtype=float).copy(),
            )
        else:
            command = np.asarray(motor_command, dtype=float)
        if command.shape != (n,):
            command = np.broadcast_to(command, (n,)).astype(float)

        # 3. inner ZOH steps, Eq. (M4): x <- [A_d | B_d] [x; w]
        xw = np.empty((n, dynamics.STATE_DIM + dynamics.INPUT_DIM))
        xw[:, 4 + dynamics.D_L] = load_disturbance
        xw[:, 4 + dynamics.TH_C] = self.contact_angle
        for _ in range(self.substeps):
            omega_m = self.state[:, W_M]
            applied = command
            if ni.motor_saturation:
                applied = _saturate(command, omega_m, p.motor_torque_limit, p.motor_no_load_speed)
            motor_side = applied + motor_disturbance
            if ni.coulomb_friction > 0.0:
                motor_side = motor_side - ni.coulomb_friction * np.tanh(
                    omega_m * (1.0 / ni.friction_smoothing_speed)
                )
            xw[:, :4] = self.state
            xw[:, 4 + dynamics.U_MS] = motor_side
            self.state = np.matmul(self._transition(), xw[:, :, None])[:, :, 0]
            if self._any_switching:
                self._advance_switch()
        self.motor_torque = applied
        self.time = self.time + self.control_period

    def _transition(self) -> np.ndarray:
        """[A_d | B_d] of each joint's current (contact, stage) mode, (N, 4, 7); cached while
        no joint is switching and contact is unchanged."""
        if self._cached_transition is None:
            G = self._G[self._table_row, self.contact.astype(np.intp), self._stage()]
            if self._any_switching:
                return G
            self._cached_transition = G
        return self._cached_transition

    def _advance_switch(self) -> None:
        p = self.params
        switching = self.level != self.target
        self.switch_elapsed = np.where(switching, self.switch_elapsed + self.sim_period, 0.0)
        done = switching & (self.switch_elapsed >= p.switch_duration - 1e-12)
        self.level = np.where(done, self.target, self.level)
        self.switch_elapsed = np.where(done, 0.0, self.switch_elapsed)
        self._any_switching = bool((self.level != self.target).any())
        self._cached_transition = None

    # ------------------------------------------------------------------ sensors
    _NOISE_BLOCK = 256

    def _noise(self, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """(3, N) scaled white noise for [z_1, w_m, w_l]; row i draws from ``rngs[i]`` in
        blocks of 256 periods (one Generator call per block keeps the single env fast)."""
        empty = self._noise_left == 0
        if np.count_nonzero(empty):
            ni = self.nonidealities
            std = np.array([ni.deflection_noise_std, ni.velocity_noise_std, ni.velocity_noise_std])
            for i in np.flatnonzero(empty):
                self._noise_block[i] = rngs[i].standard_normal((self._NOISE_BLOCK, 3)) * std
            self._noise_left[empty] = self._NOISE_BLOCK
        self._noise_left -= 1
        return self._noise_block[self._rows, self._noise_left].T

    def measure(self, rngs: Sequence[np.random.Generator]) -> Measurement:
        """Read the sensors (Eq. M10); row i draws its noise from ``rngs[i]``."""
        ni, N = self.nonidealities, self.params.gear_ratio
        state = self.state
        z1 = state[:, TH_M] / N - state[:, TH_L]
        omega_m = state[:, W_M]
        omega_l = state[:, W_L]
        if ni.deflection_noise_std > 0.0 or ni.velocity_noise_std > 0.0:
            noise = self._noise(rngs)
            z1 = z1 + noise[0]
            omega_m = omega_m + noise[1]
            omega_l = omega_l + noise[2]
        if ni.deflection_resolution > 0.0:
            q = ni.deflection_resolution
            z1 = np.rint(z1 * (1.0 / q)) * q
        return Measurement(
            torque=self.nominal_stage_stiffness[self._stage_idx] * z1,
            deflection=z1,
            deflection_rate=omega_m / N - omega_l,
            motor_velocity=omega_m,
            load_velocity=omega_l,
        )


def _saturate(
    command: np.ndarray, omega_m: np.ndarray, limit: float, no_load_speed: float
) -> np.ndarray:
    """Eq. (M8): clip u to [-tau_max min(1, 1 + w/w_0), tau_max min(1, 1 - w/w_0)]."""
    slope = limit / no_load_speed  # torque lost to back-EMF per rad/s
    upper = limit - slope * np.maximum(omega_m, 0.0)
    lower = -limit - slope * np.minimum(omega_m, 0.0)
    return np.minimum(np.maximum(command, lower), upper)


__all__ = ["Measurement", "Simulator", "TH_M", "W_L"]
