"""Adaptive Robust Control (B. Yao's ARC) of the joint torque on the strict-feedback model (M5).

Derivation in docs/controllers.md, "ARC (Eqs. C10-C19)". DRC's structure (Eqs. C3-C5) with the
model compensation of Eq. (C6) made adaptive. With the measured z_1, z_2, w_m, x_2 = w_l and the
nominal stiffness K^ of the current level or stage, the extended parameter vector and regressor

.. math::

    \\vartheta = [\\theta_0, \\theta_1', \\theta_2, \\theta_3, F_c, d]^T, \\quad
    \\varphi = [-\\dot z_{2d}, -\\hat K z_1, -z_2, x_2, -\\tanh(\\omega_m/\\omega_s), 1]^T
    \\qquad (C10)

(theta_1' = theta_1 / K, F_c the motor's Coulomb friction, d a constant motor-side torque that
lumps d_m, the load disturbance -theta_0 d_l / J_n and the steady contact term) give

.. math::

    \\theta_0 \\dot e_2 = u + \\varphi^T \\vartheta + \\tilde\\Delta            \\qquad (C11)

    u = u_a + u_{s1} + u_{s2}, \\quad u_a = -\\varphi^T \\hat\\vartheta, \\quad
    u_{s1} = -k_2 e_2, \\quad u_{s2} = -k_s e_2                                 \\qquad (C12)

    \\hat\\vartheta_{k+1} = \\mathrm{clip}(\\hat\\vartheta_k + T \\Gamma \\varphi_k e_{2,k},
    \\vartheta_{min}, \\vartheta_{max})                                        \\qquad (C13)

    h = \\sum_i (\\vartheta_{i,max} - \\vartheta_{i,min}) |\\varphi_i| + \\delta_r,
    \\quad k_s = \\min(h^2 / (4 \\varepsilon), k_{s,max})                        \\qquad (C14)

    (k_2 + k_{s,max}) T / \\theta_{0,min} \\le \\kappa_{max}                    \\qquad (C15)

    \\Gamma_d = p_d (k_2 + k_{s0})                      \\qquad (C16)

    \\Gamma_i = w_i \\Gamma_d / (\\varphi_i^{*2} \\max(1, (\\varphi_i / \\varphi_i^*)^2))
    \\qquad (C17)

    \\hat z_1^-[k] = \\hat z_1[k-1] + T (z_2[k-1] + z_2[k]) / 2, \\quad
    \\hat z_1[k] = \\hat z_1^-[k] + G_k (z_1[k] - \\hat z_1^-[k])                \\qquad (C18)

    P^- = P + q, \\quad G_k = P^- / (P^- + r), \\quad P = (1 - G_k) P^-, \\quad
    q = T^2 \\sigma_v^2, \\quad r = \\sigma_z^2 + \\Delta^2 / 12                \\qquad (C19)

The deflection observer (C18, C19) fuses the noisy encoder deflection with the integrated
deflection rate (z_2 = dz_1/dt exactly, no model parameter) with the Kalman gain of the sensors'
noise (docs/model.md, M10); its estimate z_1^ replaces the measured z_1 in e_1 and in the
spring entry of phi. It is off (G = 1) when the settings assume a noise-free deflection.

Eq. (C13) is the discrete form of the discontinuous projection Proj(Gamma phi e_2) for a
diagonal Gamma: a component at its bound stops moving outwards, so every estimate stays in
[vartheta_min, vartheta_max] whatever the noise. Adaptation is frozen while the motor saturates
in the direction of the update and while a stiffness switch runs; the estimates (per unit K for
theta_1) are carried over a switch unchanged. With Gamma = 0, zero ranges on F_c and d, no
observer (sigma_z = Delta = 0) and DRC's gains and bounds, Eqs. (C10)-(C14) are Eqs. (C3)-(C7)
exactly (``tests/test_arc.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.classical.controller import Controller, Signals
from agents.classical.drc import DRCGains, theta_bounds
from agents.classical.gains import load_gains
from dvsa_gym import dynamics
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams

ESTIMATES = ("theta_0", "theta_1_per_K", "theta_2", "theta_3", "coulomb_friction", "disturbance")
"""Names of the entries of vartheta (Eq. C10), in order."""

FRICTION_SPEED = 0.5
"""omega_s [rad/s] of the friction regressor tanh(w_m / omega_s): the documented smoothing
speed of the Coulomb model (docs/model.md, M9)."""


@dataclass(frozen=True)
class ARCSettings:
    """Projection bounds, robust term and adaptation rates of Eqs. (C13)-(C17).

    Every bound is relative to the nominal :class:`DVSAParams` the controller holds; SI units.
    """

    fraction: float = 0.4
    """+/- relative uncertainty of J_m, J_l, B_m and B_l [-] that defines the projection box of
    theta_0 ... theta_3 (Eq. 9 over the 16 vertices, free motion). Our choice: the +/- 40 % of
    the issue's robustness floors."""
    friction_max: float = 0.01
    """Upper bound of F_c^ [Nm] (lower bound 0): twice the realistic model's 5 mNm (M9)."""
    disturbance_max: float = 0.05
    """|d^| bound [Nm, motor side]: 1 Nm at the joint, five times the 0.2 Nm load steps of the
    disturbance scenarios and above the steady contact error theta_0/J_n tau (0.047 Nm at
    10 Nm)."""
    remainder_bound: float = 0.005
    """delta_r [Nm]: what no estimate covers (the 5 mNm motor ripple of the disturbance
    scenarios, the time-varying part of Delta)."""
    stability_limit: float = 0.4
    """kappa_max [-] of Eq. (C15): (k_2 + k_s,max) T / theta_0,min. The sampled e_2 loop with one
    period of delay, e_2[k+1] = e_2[k] - kappa e_2[k-1], has damping ratio 0.57 at kappa = 0.4
    and is unstable at kappa = 1 (docs/controllers.md, ARC, "Sampling (C15)")."""
    robust_share: float = 0.5
    """k_s,max / (k_2 + k_s,max) [-] when k_2 must be reduced to satisfy Eq. (C15)."""
    adaptation_pole: float = 300.0
    """p_d [rad/s] of Eq. (C16): the pole that the disturbance estimate adds, as an integral
    action would. Measured trade-off (docs/controllers.md, "ARC"): 30 rad/s leaves the 5 Hz
    motor ripple and the 0.2 Nm load step of the disturbance scenarios unrejected (family IAE
    3x gs), 300 rad/s rejects them without overshoot on the ideal steps, at 1.1-1.6x the noise
    of 30 rad/s in a 1 Nm hold (benchmarks/arc_sampling.py)."""
    adaptation_weights: tuple[float, ...] = (0.02, 0.3, 0.0, 0.3, 0.2, 1.0)
    """w_i [-] of Eq. (C17), one per entry of ESTIMATES: how fast each estimate moves relative
    to d^ at the operating point. theta_2 = N B_m (9e-5 Nm s/rad) is too small to matter and
    is not adapted; theta_0 multiplies the noisy z_2d' and adapts slowly."""
    adaptation_scale: float = 1.0
    """Common factor on Gamma (1 = Eq. C16; 0 switches adaptation off)."""
    normalized: bool = True
    """Divide Gamma_i by max(1, (phi_i / phi_i*)^2) (Eq. C17): no estimate adapts faster than
    at the operating point phi*. Without it a 5 Nm hold at level 3 adapts theta_1 and theta_3
    25 times faster than a 1 Nm hold, and passes that much more noise on."""
    design_torque: float = 1.0
    """tau* [Nm] of the operating point phi* of Eq. (C17) and of epsilon (Eq. C9)."""
    prediction_horizon: float = 1.0
    """n_p [periods]: evaluate the spring term of Eq. (C10) at the deflection predicted n_p
    periods ahead, z_1 + n_p T z_2. 1 = the instant the command acts: the hardware applies each
    command one period late (docs/model.md), and the delayed cancellation of a stiff spring
    leaves theta_1 K (z_1(t) - z_1(t - T)), which drives the 1.7 kHz limit cycle on plants with
    a light motor (docs/controllers.md, ARC, "Sampling (C15)")."""
    initial_friction: float = 0.0
    """F_c^(0) [Nm]: the nominal model has no friction."""
    deflection_noise: float = 2.0e-6
    """sigma_z [rad] the deflection observer (Eqs. C18, C19) assumes for the encoder pair's
    white noise: the sensor's 2e-6 rad (docs/model.md, M10). 0 together with
    ``deflection_resolution = 0`` turns the observer off (z_1^ = z_1)."""
    deflection_resolution: float = 2.0 * np.pi / 2**23
    """Delta [rad] of the load encoder (M10: 23 bit); enters Eq. (C19) as Delta^2 / 12."""
    rate_noise: float = 1.0e-3
    """sigma_v [rad/s] of the measured deflection rate z_2 = w_m / N - w_l: the velocity
    sensors' 1e-3 rad/s on w_l (M10; w_m's noise enters divided by N = 20 and is neglected)."""

    def __post_init__(self) -> None:
        checks = {
            "fraction": (self.fraction, 0.0, 0.99),
            "friction_max": (self.friction_max, 0.0, np.inf),
            "disturbance_max": (self.disturbance_max, 0.0, np.inf),
            "remainder_bound": (self.remainder_bound, 0.0, np.inf),
            "stability_limit": (self.stability_limit, 1e-6, 1.0),
            "robust_share": (self.robust_share, 0.0, 1.0),
            "adaptation_pole": (self.adaptation_pole, 0.0, np.inf),
            "adaptation_scale": (self.adaptation_scale, 0.0, np.inf),
            "design_torque": (self.design_torque, 1e-9, np.inf),
            "initial_friction": (self.initial_friction, 0.0, self.friction_max),
            "prediction_horizon": (self.prediction_horizon, 0.0, 10.0),
            "deflection_noise": (self.deflection_noise, 0.0, np.inf),
            "deflection_resolution": (self.deflection_resolution, 0.0, np.inf),
            "rate_noise": (self.rate_noise, 0.0, np.inf),
        }
        for name, (value, lo, hi) in checks.items():
            if not (np.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"ARCSettings.{name} must be in [{lo}, {hi}], got {value!r}")
        w = self.adaptation_weights
        if len(w) != len(ESTIMATES) or any(not (np.isfinite(x) and x >= 0) for x in w):
            raise ValueError(
                f"ARCSettings.adaptation_weights must hold {len(ESTIMATES)} finite values >= 0 "
                f"(one per {ESTIMATES}), got {w!r}"
            )


def parameter_bounds(params: DVSAParams, settings: ARCSettings) -> tuple[np.ndarray, np.ndarray]:
    """(vartheta_min, vartheta_max) of Eq. (C13), theta_1 per unit K."""
    lo, hi = theta_bounds(params, settings.fraction)
    lo = np.concatenate([lo[:4], [0.0, -settings.disturbance_max]])
    hi = np.concatenate([hi[:4], [settings.friction_max, settings.disturbance_max]])
    return lo, hi


def nominal_estimates(params: DVSAParams, settings: ARCSettings) -> np.ndarray:
    """vartheta^(0): the nominal free-motion theta_0 ... theta_3, F_c^(0), d^ = 0."""
    th = dynamics.strict_feedback_coefficients(params, 1.0, False).as_array()
    return np.concatenate([th[:4], [settings.initial_friction, 0.0]])


def observer_noise(settings: ARCSettings, control_period: float) -> tuple[float, float]:
    """(q, r) of Eq. (C19): the random walk's intensity per period q = T^2 sigma_v^2 [rad^2]
    and the deflection measurement's variance r = sigma_z^2 + Delta^2 / 12 [rad^2].
    (Consecutive trapezoid increments share a rate sample; summed over the many periods of the
    observer's time constant they are T sum_k v_k, a random walk of T^2 sigma_v^2 per period.)"""
    r = settings.deflection_noise**2 + settings.deflection_resolution**2 / 12.0
    q = (control_period * settings.rate_noise) ** 2
    return q, r


def observer_gain(settings: ARCSettings, control_period: float) -> float:
    """G [-] of the deflection observer in steady state, Eq. (C19): the Kalman gain of
    z_1[k] = z_1[k-1] + T (z_2[k-1] + z_2[k]) / 2 + w, Var w = q, measured z_1 + n, Var n = r.
    1 (no filtering) when the deflection is noise-free (r = 0)."""
    q, r = observer_noise(settings, control_period)
    if r == 0.0:
        return 1.0
    prior = 0.5 * (q + np.sqrt(q * q + 4.0 * q * r))
    return float(prior / (prior + r))


def sampled_loop_damping(kappa: float) -> float:
    """Damping ratio of the roots of z^2 - z + kappa (the e_2 loop with one period of delay);
    1 for real roots, <= 0 when unstable (kappa >= 1)."""
    if kappa <= 0.25:
        return 1.0
    if kappa >= 1.0:
        return 0.0
    radius = np.sqrt(kappa)
    angle = np.arccos(1.0 / (2.0 * radius))
    return float(-np.log(radius) / np.hypot(np.log(radius), angle))


def arc_gains(
    params: DVSAParams,
    control_period: float,
    drc_gains: Sequence[DRCGains],
    drc_i_gains: Sequence[DRCGains],
    settings: ARCSettings,
) -> tuple[list[DRCGains], float]:
    """Per-level (k_1, k_2, omega_f) and k_s,max for ARC from the designed DRC gains, Eq. (C15).

    omega_f is DRC's; k_1 the larger of DRC's and DRC-I's designed k_1 (a stiffer e_1 loop is
    what the one-period prediction of the spring term needs at level 1: with DRC's 818 rad/s
    the ideal step overshoots 9.8 %, with DRC-I's 2535 rad/s 0.0 %); k_2 is lowered where needed
    so that k_2 + k_s,max keeps the sampled e_2 loop within ``stability_limit`` on the smallest
    theta_0 of the projection box.
    """
    lo, _ = parameter_bounds(params, settings)
    k_total = settings.stability_limit * lo[0] / control_period
    k_s_max = settings.robust_share * k_total
    gains = []
    for g, gi in zip(drc_gains, drc_i_gains, strict=True):
        k1 = max(float(g.k1), float(gi.k1))
        k2 = min(float(g.k2), k_total - k_s_max)
        gains.append(DRCGains(k1, k2, float(g.prefilter_bandwidth)))
    return gains, k_s_max


class ARC(Controller):
    """Adaptive Robust Control of the joint torque, Eqs. (C10)-(C17).

    Args:
        params: nominal parameters (vartheta^(0) and the projection box).
        control_period: T [s].
        level_gains: one :class:`DRCGains` (k_1, k_2, omega_f) per level.
        robust_gain_max: k_s,max [Nm s/rad] of Eq. (C14).
        settings: bounds, robust term and adaptation rates.
        layout: observation index map.
    """

    name = "arc"

    def __init__(
        self,
        params: DVSAParams,
        control_period: float,
        level_gains: Sequence[DRCGains],
        robust_gain_max: float,
        settings: ARCSettings | None = None,
        layout: ObservationLayout | None = None,
    ) -> None:
        if len(level_gains) != params.num_levels:
            raise ValueError(
                f"level_gains must hold one DRCGains per level ({params.num_levels}), got "
                f"{len(level_gains)}"
            )
        if not (np.isfinite(robust_gain_max) and robust_gain_max >= 0):
            raise ValueError(f"robust_gain_max must be a finite number >= 0, got {robust_gain_max}")
        self.settings = settings if settings is not None else ARCSettings()
        s = self.settings
        self.level_gains = tuple(level_gains)
        self._tables = {
            name: np.array([float(getattr(g, name)) for g in level_gains])
            for name in ("k1", "k2", "prefilter_bandwidth")
        }
        self.robust_gain_max = float(robust_gain_max)
        self.lower, self.upper = parameter_bounds(params, s)
        """vartheta_min, vartheta_max of Eq. (C13)."""
        self.initial = nominal_estimates(params, s)
        self.range = self.upper - self.lower
        # Eq. (C9) with the ARC ranges: h* at the steady state of a tau* step (load free).
        tau = s.design_torque
        h_star = (
            self.range[1] * tau
            + self.range[3] * tau / params.load_damping
            + self.range[4]
            + self.range[5]
            + s.remainder_bound
        )
        self.design_bound = h_star
        self.epsilon = h_star * h_star / (4.0 * self.robust_gain_max) if robust_gain_max else 0.0
        """epsilon [Nm rad/s] of Eq. (C14), chosen as in Eq. (C9)."""
        # Eq. (C17): phi* at the same operating point (z_2d' and z_2 are 0 there; their scale is
        # the prefilter's: z_2d' ~ omega_f^2 tau*/K, z_2 ~ omega_f tau*/K at level 0).
        K0 = float(params.level_stiffness[0])
        w_f = float(self._tables["prefilter_bandwidth"][0])
        self.regressor_scale = np.array(
            [w_f * w_f * tau / K0, tau, w_f * tau / K0, tau / params.load_damping, 1.0, 1.0]
        )
        """phi* of Eq. (C17)."""
        self._lead = s.prediction_horizon * control_period
        self.observer_gain = observer_gain(s, control_period)
        """G [-] of the deflection observer in steady state, Eq. (C19)."""
        self._observer_q, self._observer_r = observer_noise(s, control_period)
        super().__init__(params, control_period, layout)

    @classmethod
    def from_gains(
        cls,
        params: DVSAParams,
        control_period: float,
        layout: ObservationLayout | None = None,
        path: str | None = None,
        settings: ARCSettings | None = None,
    ) -> ARC:
        """ARC with gains derived from the designed ``drc`` and ``drc-i`` gains
        (``agents/classical/gains.json``) by :func:`arc_gains`; no search of its own."""
        settings = settings if settings is not None else ARCSettings()
        data = load_gains(path, params, control_period)
        drc = [DRCGains(**g) for g in data["drc"]["levels"]]
        drc_i = [DRCGains(**g) for g in data["drc-i"]["levels"]]
        gains, k_s_max = arc_gains(params, control_period, drc, drc_i, settings)
        return cls(params, control_period, gains, k_s_max, settings, layout)

    def _allocate(self, num_envs: int) -> None:
        self.estimates = np.tile(self.initial, (num_envs, 1))
        """vartheta^ (N, 6), entries named by :data:`ESTIMATES`."""
        self.robust_gain = np.zeros(num_envs)
        """k_s of the latest period [Nm s/rad]."""
        self.deflection_estimate = np.zeros(num_envs)
        """z_1^ [rad] of the deflection observer (Eq. C18) after the latest period."""
        self._previous_rate = np.zeros(num_envs)
        self._observer_fresh = np.ones(num_envs, dtype=bool)
        self.deflection_variance = np.zeros(num_envs)
        """P [rad^2] of the deflection observer (Eq. C19's recursion) after the latest period."""

    def _reset_rows(self, mask: np.ndarray) -> None:
        self.estimates[mask] = self.initial
        self.robust_gain[mask] = 0.0
        self._observer_fresh[mask] = True

    def observe_deflection(self, deflection: np.ndarray, deflection_rate: np.ndarray) -> np.ndarray:
        """z_1^ of Eq. (C18) from the measured z_1 and z_2 of this period (updates the state).

        A row's first period after a reset starts at the measured z_1 with P = r; the gain then
        follows the Kalman recursion P^- = P + q, G_k = P^- / (P^- + r), P = (1 - G_k) P^-, which
        falls from 1/2 to the steady-state G of Eq. (C19) within a few time constants."""
        q, r = self._observer_q, self._observer_r
        prior = self.deflection_estimate + 0.5 * self.control_period * (
            self._previous_rate + deflection_rate
        )
        prior_variance = self.deflection_variance + q
        denominator = prior_variance + r
        G = np.divide(prior_variance, denominator, out=np.ones_like(prior), where=denominator > 0)
        estimate = prior + G * (deflection - prior)
        fresh = self._observer_fresh
        self.deflection_estimate = np.where(fresh, deflection, estimate)
        self.deflection_variance = np.where(fresh, r, (1.0 - G) * prior_variance)
        self._observer_fresh[:] = False
        self._previous_rate = deflection_rate.copy()
        return self.deflection_estimate

    def _prefilter_bandwidth(self, stiffness: np.ndarray) -> np.ndarray:
        return self.scheduled(self._tables["prefilter_bandwidth"])

    def adaptation_rates(self, k1: np.ndarray, k2: np.ndarray) -> np.ndarray:
        """Gamma (N, 6) of Eqs. (C16)-(C17) for each row's k_1, k_2."""
        s = self.settings
        k_s0 = np.minimum(
            (self.range[4] + self.range[5] + s.remainder_bound) ** 2
            / (4.0 * max(self.epsilon, 1e-300)),
            self.robust_gain_max,
        )
        gamma_d = s.adaptation_scale * s.adaptation_pole * (k2 + k_s0)  # Eq. (C16)
        weights = np.asarray(s.adaptation_weights) / self.regressor_scale**2  # Eq. (C17)
        return gamma_d[:, None] * weights[None, :]

    def _law(self, s: Signals) -> np.ndarray:
        K = s.stiffness
        k1 = self.scheduled(self._tables["k1"])
        k2 = self.scheduled(self._tables["k2"])
        # Eq. (C3): desired deflection, its derivatives and the errors (as DRC).
        z1d = s.target / K
        z1d_rate = s.target_rate / K
        z1d_acc = s.target_acceleration / K
        z1 = self.observe_deflection(s.deflection, s.deflection_rate)  # Eq. (C18)
        e1 = z1 - z1d
        z2d = z1d_rate - k1 * e1
        e2 = s.deflection_rate - z2d
        z2d_rate = z1d_acc - k1 * (s.deflection_rate - z1d_rate)  # Eq. (C5)
        # Eq. (C10): the regressor.
        phi = np.stack(
            [
                -z2d_rate,
                -K * (z1 + self._lead * s.deflection_rate),
                -s.deflection_rate,
                s.load_velocity,
                -np.tanh(s.motor_velocity / FRICTION_SPEED),
                np.ones_like(K),
            ],
            axis=1,
        )
        th = self.estimates
        u_a = -np.einsum("ni,ni->n", phi, th)  # Eq. (C12)
        h = np.abs(phi) @ self.range + self.settings.remainder_bound  # Eq. (C14)
        k_s = np.minimum(h * h / (4.0 * max(self.epsilon, 1e-300)), self.robust_gain_max)
        self.robust_gain = k_s
        u = u_a - (k2 + k_s) * e2
        # Eq. (C13): projected adaptation, frozen while saturated against the update's effect
        # (a larger d^ lowers u) and while the stiffness moves.
        gamma = self.adaptation_rates(k1, k2)
        if self.settings.normalized:
            gamma = gamma / np.maximum(1.0, (phi / self.regressor_scale) ** 2)
        limit = self.motor_torque_limit
        update = self.control_period * gamma * phi * e2[:, None]
        effect = -update * phi  # sign of the change of u_a that the update causes
        blocked = ((u >= limit)[:, None] & (effect > 0)) | ((u <= -limit)[:, None] & (effect < 0))
        blocked |= s.switching[:, None]
        self.estimates = np.clip(
            np.where(blocked, th, th + update), self.lower[None, :], self.upper[None, :]
        )
        return u
