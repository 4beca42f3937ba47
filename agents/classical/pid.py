"""PID torque controller with one gain set for every stiffness level (paper Sec. 4.1, Eq. 8).

.. math::

    e = \\tau_d - \\hat\\tau, \\qquad
    u = K_p e + I + K_d (\\dot\\tau_d - \\hat K z_2), \\qquad
    I_{k+1} = \\mathrm{clip}(I_k + T K_i e_k, \\pm\\tau_{max})   \\qquad \\text{(Eq. C2)}

Notation: tau_d, tau_d' prefiltered target and its rate (Eq. C1) [Nm, Nm/s]; tau^ = K^ z_1
measured torque [Nm]; K^ z_2 measured torque rate [Nm/s] (nominal stiffness times the measured
deflection rate z_2, so no numerical differentiation is needed); I integral term, stored in
motor-torque units [Nm] so that a gain change never bumps the output; K_p [-] (motor Nm per
joint Nm), K_i [1/s], K_d [s]; T control period [s]; tau_max motor torque limit [Nm].

The paper's Eq. (7) writes the error as e_1 = z_1 - y_d in deflection units; we use the torque
error with the opposite sign, so all gains are positive (docs/controllers.md, Eq. C2).
Anti-windup: the integrator is frozen while the output saturates in the direction of the
error (conditional integration) and clamped to +/- tau_max.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from agents.classical.controller import Controller, Signals
from agents.classical.gains import load_gains
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams


@dataclass(frozen=True)
class PIDGains:
    """One PID gain set of Eq. (C2); each field a float, or an (N,) array to run N candidate
    designs as N rows (used by :mod:`agents.classical.design`)."""

    kp: float | np.ndarray
    """K_p [-], motor torque per joint-torque error."""
    ki: float | np.ndarray
    """K_i [1/s], integral gain."""
    kd: float | np.ndarray
    """K_d [s], derivative gain on the torque-rate error."""
    prefilter_bandwidth: float | np.ndarray
    """omega_f [rad/s] of the reference prefilter (Eq. C1)."""
    derivative_filter: float | np.ndarray = 0.0
    """T_f [s], time constant of the first-order low-pass on the derivative term (0: none)."""

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


class PID(Controller):
    """Parallel PID on the torque error, Eq. (C2), one gain set for all levels.

    Args:
        params: nominal parameters.
        control_period: T [s].
        gains: the gain set; :meth:`from_gains` reads it from ``agents/classical/gains.json``.
        layout: observation index map.
    """

    name = "pid"

    def __init__(
        self,
        params: DVSAParams,
        control_period: float,
        gains: PIDGains,
        layout: ObservationLayout | None = None,
    ) -> None:
        self.gains = gains
        super().__init__(params, control_period, layout)

    @classmethod
    def from_gains(
        cls,
        params: DVSAParams,
        control_period: float,
        layout: ObservationLayout | None = None,
        path: str | None = None,
    ) -> PID:
        """The controller with the designed gains of ``agents/classical/gains.json`` (or
        ``path``)."""
        entry = load_gains(path, params, control_period)["pid"]
        return cls(params, control_period, PIDGains(**entry["gains"]), layout)

    def _allocate(self, num_envs: int) -> None:
        self.integral = np.zeros(num_envs)
        """I [Nm] of Eq. (C2), in motor-torque units."""
        self.derivative = np.zeros(num_envs)
        """D [Nm], the low-passed derivative term K_d de/dt of Eq. (C2)."""

    def _reset_rows(self, mask: np.ndarray) -> None:
        self.integral[mask] = 0.0
        self.derivative[mask] = 0.0

    def _scheduled(self, stiffness: np.ndarray) -> tuple[np.ndarray, ...]:
        """(K_p, K_i, K_d, T_f) of each row; one fixed set here, interpolated per level in GS."""
        g = self.gains
        return tuple(np.asarray(x, dtype=float) for x in (g.kp, g.ki, g.kd, g.derivative_filter))

    def _prefilter_bandwidth(self, stiffness: np.ndarray) -> np.ndarray:
        return np.asarray(self.gains.prefilter_bandwidth, dtype=float)

    def _law(self, s: Signals) -> np.ndarray:
        kp, ki, kd, t_f = self._scheduled(s.stiffness)
        error = s.target - s.torque
        error_rate = s.target_rate - s.stiffness * s.deflection_rate
        # D' = (K_d de/dt - D) / T_f, exact for a held input; T_f = 0 passes K_d de/dt through.
        alpha = np.exp(-self.control_period / np.maximum(t_f, 1e-12))
        self.derivative = alpha * self.derivative + (1.0 - alpha) * kd * error_rate
        u = kp * error + self.integral + self.derivative
        limit = self.motor_torque_limit
        winding_up = ((u >= limit) & (error > 0)) | ((u <= -limit) & (error < 0))
        self.integral = np.where(
            winding_up,
            self.integral,
            np.clip(self.integral + self.control_period * ki * error, -limit, limit),
        )
        return u
