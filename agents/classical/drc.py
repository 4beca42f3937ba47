"""Deterministic Robust Control (paper Sec. 4.2, Eqs. 9-19) on the strict-feedback model Eq. (M5).

Re-derivation (docs/controllers.md, "DRC"). With the measured deflection z_1, deflection rate
z_2 and load velocity x_2 = w_l, and the nominal stiffness K^ of the current level or stage:

.. math::

    z_{1d} = \\tau_d / \\hat K, \\quad e_1 = z_1 - z_{1d}, \\quad
    z_{2d} = \\dot z_{1d} - k_1 e_1, \\quad e_2 = z_2 - z_{2d}          \\qquad (C3)

    \\dot e_1 = -k_1 e_1 + e_2,  \\qquad
    \\theta_0 \\dot e_2 = u + \\psi^T \\theta + \\Delta                 \\qquad (C4)

    \\psi = [-\\dot z_{2d}, -z_1, -z_2, x_2, x_1 - \\theta_c]^T, \\quad
    \\dot z_{2d} = \\ddot z_{1d} - k_1 (z_2 - \\dot z_{1d})             \\qquad (C5)

    u = u_a + u_{s1} + u_{s2}, \\quad u_a = -\\psi^T \\hat\\theta, \\quad
    u_{s1} = -k_2 e_2, \\quad u_{s2} = -\\min(h^2 / (4 \\varepsilon), k_{s,max}) e_2  (C6)

    h = \\sum_i (\\theta_{i,max} - \\theta_{i,min}) |\\psi_i| + \\delta          \\qquad (C7)

    \\theta_0 \\dot e_2 = -(k_2 + k_s) e_2 - \\psi^T \\tilde\\theta + \\Delta       \\qquad (C8)

    \\varepsilon = h^{*2} / (4 k_{s,max}),  h^* = h \\text{ at the steady state of a }
    \\tau^* \\text{ step}                                                        \\qquad (C9)

Nominally e_1 and e_2 decay with poles -k_1 and -(k_2 + k_s)/theta_0 (Eq. C8); with the robust
term, V = theta_0 e_2^2 / 2 obeys V' <= -k_2 e_2^2 + epsilon whenever the ceiling k_s,max is
not active (conditions i, ii of Eq. 18).

Choices, each explained in docs/controllers.md:

- theta-hat from :func:`dvsa_gym.dynamics.strict_feedback_coefficients` with the nominal
  parameters, free motion (K_e = 0, so theta_4^ = 0): the load angle x_1 - theta_c that the
  theta_4 term needs is not measured (only deflection and velocities are) and contact is not
  observed; contact enters as an unmodelled disturbance (handled by the integral variant).
- Eq. (17) with the paper's product of 2-norms mixes units (Nm/rad times rad/s^2); Eq. (C7) is
  the tightest member of the family ||D^-1 (theta_max - theta_min)|| ||D psi|| over diagonal
  scalings D, i.e. the same bound written per regressor.
- k_s,max: the robust gain is capped at a fraction of theta_0 / T, beyond which the sampled
  e_2 loop (one period of delay on the hardware) stops being well damped; epsilon (Eq. C9)
  puts the cap exactly at the steady state of the paper's 1 Nm test, so the robust gain
  varies with h over the operating range instead of being negligible or always capped.
- ``integral=True`` (controller name ``drc-i``) adds u_I with u_I' = -k_I (tau^ - tau_d): a
  deviation from the paper, so that a constant model mismatch (any theta, contact) leaves no
  steady-state torque error. k_I = p_I k_1 (k_2 + k_s0) / K^ puts the added closed-loop pole near
  -p_I (k_s0 the robust gain at h = delta). The integral is frozen while saturated and while a
  stiffness switch runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from agents.classical.controller import Controller, Signals
from agents.classical.gains import load_gains
from dvsa_gym import dynamics
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams


@dataclass(frozen=True)
class DRCGains:
    """DRC gains of one level, Eqs. (C3)-(C7); a field may be an (N,) array (N candidates)."""

    k1: float | np.ndarray
    """k_1 [rad/s], first-stage gain (pole of e_1)."""
    k2: float | np.ndarray
    """k_2 [Nm s/rad], linear stabilizing feedback on e_2 (Eq. 14)."""
    prefilter_bandwidth: float | np.ndarray
    """omega_f [rad/s] of the reference prefilter (Eq. C1)."""
    integral_pole: float | np.ndarray = 0.0
    """p_I [rad/s] of the integral action (``drc-i`` only; 0 disables)."""

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class UncertaintySet:
    """Omega_theta and Omega_Delta of Eq. (9) and the choice of epsilon (docs/controllers.md,
    "DRC bounds and epsilon")."""

    fraction: float = 0.3
    """+/- relative uncertainty of J_m, J_l, B_m and B_l [-] (our design choice: the
    evaluation's +/- 30 % mismatch cases)."""
    disturbance_bound: float = 0.005
    """delta [Nm], bound on the lumped disturbance Delta: the 0.005 Nm motor Coulomb friction
    of ``NonIdealities.realistic()`` (docs/model.md), which the nominal model leaves out."""
    robust_gain_ceiling: float = 0.25
    """kappa [-]: k_s,max = kappa theta_0^ / T. 0.25 keeps the sampled e_2 loop with one period
    of delay, e_2[k+1] = e_2[k] - kappa e_2[k-1], critically damped or better."""
    design_torque: float = 1.0
    """tau* [Nm]: epsilon is chosen so that the robust gain h^2 / (4 epsilon) reaches k_s,max
    exactly at the steady state of a tau* step (the paper's 1 Nm test), Eq. (C9)."""


def theta_bounds(params: DVSAParams, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """(theta_min, theta_max) over the box J_m, J_l, B_m, B_l in (1 -/+ fraction) x nominal,
    free motion, for K = 1 Nm/rad: theta_1 scales with K, the others do not.

    Each theta of Eq. (M5) is monotone in each parameter, so the 16 vertices of the box hold
    the extremes.
    """
    corners = []
    for jm in (1 - fraction, 1 + fraction):
        for jl in (1 - fraction, 1 + fraction):
            for bm in (1 - fraction, 1 + fraction):
                for bl in (1 - fraction, 1 + fraction):
                    q = params.replace(
                        motor_inertia=params.motor_inertia * jm,
                        load_inertia=params.load_inertia * jl,
                        motor_damping=params.motor_damping * bm,
                        load_damping=params.load_damping * bl,
                    )
                    c = dynamics.strict_feedback_coefficients(q, 1.0, False)
                    corners.append(c.as_array())
    corners = np.array(corners)
    return corners.min(axis=0), corners.max(axis=0)


def design_epsilon(
    params: DVSAParams, uncertainty: UncertaintySet, control_period: float
) -> tuple[float, float]:
    """(epsilon [Nm rad/s], h* [Nm]) of Eq. (C9): epsilon = h*^2 / (4 k_s,max).

    h* is Eq. (C7) at the steady state of a tau* step with the load free: z_1 = tau*/K,
    z_2 = 0, z_2d' = 0 and w_l = tau*/B_l, so h* = dtheta_1' tau* + dtheta_3 tau*/B_l + delta
    (dtheta_1' the theta_1 range per unit K), the same at every level. Below that operating
    point the robust gain falls with h^2, above it the ceiling holds it at k_s,max.
    """
    lo, hi = theta_bounds(params, uncertainty.fraction)
    d = hi - lo
    tau = uncertainty.design_torque
    h = d[1] * tau + d[3] * tau / params.load_damping + uncertainty.disturbance_bound
    theta_0 = params.gear_ratio * params.motor_inertia
    k_max = uncertainty.robust_gain_ceiling * theta_0 / control_period
    return h * h / (4.0 * k_max), h


class DRC(Controller):
    """Deterministic Robust Control of the joint torque, Eqs. (C3)-(C7), gains per level.

    Args:
        params: nominal parameters (theta-hat of Eq. M5).
        control_period: T [s].
        level_gains: one :class:`DRCGains` per level, lowest stiffness first.
        uncertainty: Omega_theta, delta and the robust-gain ceiling.
        integral: add the integral action (``drc-i``, a deviation from the paper).
        layout: observation index map.
    """

    name = "drc"

    def __init__(
        self,
        params: DVSAParams,
        control_period: float,
        level_gains: Sequence[DRCGains],
        uncertainty: UncertaintySet | None = None,
        integral: bool = False,
        layout: ObservationLayout | None = None,
    ) -> None:
        if len(level_gains) != params.num_levels:
            raise ValueError(
                f"level_gains must hold one DRCGains per level ({params.num_levels}), got "
                f"{len(level_gains)}"
            )
        self.level_gains = tuple(level_gains)
        self.uncertainty = uncertainty if uncertainty is not None else UncertaintySet()
        self.integral = bool(integral)
        if integral:
            self.name = "drc-i"
        self._tables = {
            name: np.array([np.asarray(getattr(g, name), dtype=float) for g in level_gains])
            for name in ("k1", "k2", "prefilter_bandwidth", "integral_pole")
        }
        nominal = dynamics.strict_feedback_coefficients(params, 1.0, False)
        self.theta_hat_unit = nominal.as_array()
        """theta^ of Eq. (M5) at K = 1 Nm/rad (theta_1 scales with K)."""
        lo, hi = theta_bounds(params, self.uncertainty.fraction)
        self.theta_range_unit = hi - lo
        """theta_max - theta_min at K = 1 Nm/rad (Eq. 9)."""
        self.robust_gain_max = (
            self.uncertainty.robust_gain_ceiling * float(nominal.theta_0) / control_period
        )
        """k_s,max [Nm s/rad] of Eq. (C6)."""
        self.epsilon, self.design_bound = design_epsilon(params, self.uncertainty, control_period)
        """epsilon [Nm rad/s] and h* [Nm] of Eq. (C9)."""
        super().__init__(params, control_period, layout)

    @classmethod
    def from_gains(
        cls,
        params: DVSAParams,
        control_period: float,
        layout: ObservationLayout | None = None,
        path: str | None = None,
        integral: bool = False,
    ) -> DRC:
        """The controller with the designed gains of ``agents/classical/gains.json`` (or
        ``path``)."""
        entry = load_gains(path, params, control_period)["drc-i" if integral else "drc"]
        gains = [DRCGains(**g) for g in entry["levels"]]
        uncertainty = UncertaintySet(**entry["uncertainty"])
        return cls(params, control_period, gains, uncertainty, integral, layout)

    def _allocate(self, num_envs: int) -> None:
        self.integral_torque = np.zeros(num_envs)
        """u_I [Nm] of the integral variant."""
        self.robust_gain = np.zeros(num_envs)
        """k_s of the latest period [Nm s/rad] (for inspection)."""

    def _reset_rows(self, mask: np.ndarray) -> None:
        self.integral_torque[mask] = 0.0
        self.robust_gain[mask] = 0.0

    def _prefilter_bandwidth(self, stiffness: np.ndarray) -> np.ndarray:
        return self.scheduled(self._tables["prefilter_bandwidth"])

    def _law(self, s: Signals) -> np.ndarray:
        """Eqs. (C3)-(C7) (and the integral action of ``drc-i``) for every row in one compiled
        pass, :func:`drc_law`."""
        k1 = self.scheduled(self._tables["k1"])
        k2 = self.scheduled(self._tables["k2"])
        p_I = self.scheduled(self._tables["integral_pole"]) if self.integral else k1
        n = k1.shape[0]
        u = np.empty(n)
        self.robust_gain = np.empty(n)
        integral_torque = np.empty(n)
        drc_law(
            s.target,
            s.target_rate,
            s.target_acceleration,
            s.deflection,
            s.deflection_rate,
            s.load_velocity,
            s.torque,
            s.stiffness,
            s.switching,
            k1,
            k2,
            p_I,
            self.theta_hat_unit,
            self.theta_range_unit,
            float(self.epsilon),
            float(self.robust_gain_max),
            float(self.uncertainty.disturbance_bound),
            self.integral,
            float(self.motor_torque_limit),
            self.control_period,
            self.integral_torque,
            integral_torque,
            self.robust_gain,
            u,
        )
        if self.integral:
            self.integral_torque = integral_torque
        return u


@njit(cache=True, error_model="numpy")
def drc_law(
    target,
    target_rate,
    target_acceleration,
    deflection,
    deflection_rate,
    load_velocity,
    torque,
    K,
    switching,
    k1,
    k2,
    p_I,
    th,
    dth,
    epsilon,
    robust_gain_max,
    disturbance_bound,
    integral,
    limit,
    T,
    integral_torque,
    next_integral_torque,
    robust_gain,
    u,
):
    """DRC's motor torque u (before the motor limit) of every row into ``u`` (N,):
    Eq. (C3) z_1d = tau_d / K^ and its derivatives, e_1, z_2d, e_2; Eq. (C5) z_2d'; Eq. (C6)
    u = u_a - (k_2 + k_s) e_2 with u_a = -psi^T theta^ (``th``: theta^ at K = 1 Nm/rad) and
    k_s = min(h^2 / (4 epsilon), k_s,max) into ``robust_gain``, h of Eq. (C7) (``dth``:
    theta_max - theta_min at K = 1 Nm/rad, ``disturbance_bound`` delta). With ``integral``
    (``drc-i``): u += u_I, and u_I <- clip(u_I - T k_I (tau^ - tau_d), -limit, limit) into
    ``next_integral_torque`` with k_I = p_I k_1 (k_2 + k_s0) / K^, frozen while saturated in
    the error's direction and while ``switching``. The arithmetic is NumPy's, in its order."""
    eps = max(epsilon, 1e-300)
    k_s0 = min(disturbance_bound * disturbance_bound / (4.0 * eps), robust_gain_max)
    for i in range(u.shape[0]):
        Ki = K[i]
        z1 = deflection[i]
        z2 = deflection_rate[i]
        w_l = load_velocity[i]
        z1d = target[i] / Ki
        z1d_rate = target_rate[i] / Ki
        z1d_acc = target_acceleration[i] / Ki
        e1 = z1 - z1d
        z2d = z1d_rate - k1[i] * e1
        e2 = z2 - z2d
        z2d_rate = z1d_acc - k1[i] * (z2 - z1d_rate)  # Eq. (C5)
        u_a = th[0] * z2d_rate + th[1] * Ki * z1 + th[2] * z2  # Eq. (C6)
        u_a = u_a - th[3] * w_l
        h = (  # Eq. (C7)
            dth[0] * abs(z2d_rate)
            + dth[1] * Ki * abs(z1)
            + dth[2] * abs(z2)
            + dth[3] * abs(w_l)
            + disturbance_bound
        )
        k_s = np.minimum(h * h / (4.0 * eps), robust_gain_max)
        robust_gain[i] = k_s
        ui = u_a - (k2[i] + k_s) * e2
        if integral:
            k_I = p_I[i] * k1[i] * (k2[i] + k_s0) / Ki
            error = torque[i] - target[i]
            ui = ui + integral_torque[i]
            winding_up = (ui >= limit and error < 0) or (ui <= -limit and error > 0)
            if winding_up or switching[i]:
                next_integral_torque[i] = integral_torque[i]
            else:
                moved = integral_torque[i] - T * k_I * error
                next_integral_torque[i] = np.minimum(np.maximum(moved, -limit), limit)
        u[i] = ui
