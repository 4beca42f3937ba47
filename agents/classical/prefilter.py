"""Reference prefilter shared by all controllers: a smooth torque target from a raw reference.

A step in the torque reference has an impulsive derivative, which a model-based law (DRC needs
the first and second derivatives of the target, docs/controllers.md Eq. C10) cannot use, and
which kicks the proportional and derivative terms of a PID into the motor limit. Every
controller therefore tracks the output of a critically damped second-order filter,

.. math::

    \\ddot\\tau_d + 2 \\omega_f \\dot\\tau_d + \\omega_f^2 \\tau_d = \\omega_f^2 r,
    \\qquad \\text{(Eq. C1)}

discretized exactly (zero-order hold on r), which also provides the exact derivatives
:math:`\\dot\\tau_d, \\ddot\\tau_d`. A step of height r reaches the 2 % band after
:math:`5.83/\\omega_f` (root of :math:`(1 + \\omega_f t) e^{-\\omega_f t} = 0.02`) and never
overshoots.

Notation: r raw reference [Nm]; tau_d, tau_d', tau_d'' target and its derivatives [Nm, Nm/s,
Nm/s^2]; omega_f bandwidth [rad/s], one value per row (it may be gain-scheduled).
"""

from __future__ import annotations

import numpy as np
from numba import njit

SETTLING_FACTOR = 5.8339
"""omega_f * t at which the step response of Eq. (C1) enters the 2 % band and stays there."""


class ReferencePrefilter:
    """Batched critically damped second-order filter, Eq. (C1), exact ZOH discretization.

    Args:
        control_period: T [s], one :meth:`step` per control period.
        num_envs: N rows.
    """

    def __init__(self, control_period: float, num_envs: int) -> None:
        self.control_period = float(control_period)
        self.target = np.zeros(num_envs)
        """tau_d [Nm] at the current sample."""
        self.rate = np.zeros(num_envs)
        """tau_d' [Nm/s] at the current sample."""

    def reset(self, value: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Start the rows in ``mask`` (all if None) at rest at ``value`` (bumpless start)."""
        if mask is None:
            self.target = np.array(value, dtype=float, copy=True).reshape(self.target.shape)
            self.rate = np.zeros_like(self.target)
        else:
            self.target[mask] = np.broadcast_to(value, self.target.shape)[mask]
            self.rate[mask] = 0.0

    def acceleration(self, reference: np.ndarray, bandwidth: np.ndarray) -> np.ndarray:
        """tau_d'' [Nm/s^2] at the current sample for input ``reference`` (Eq. C1)."""
        w, r = self._per_row(bandwidth), self._per_row(reference)
        out = np.empty(self.target.shape)
        prefilter_acceleration(r, w, self.target, self.rate, out)
        return out

    def step(self, reference: np.ndarray, bandwidth: np.ndarray) -> None:
        """Advance one period with ``reference`` held (exact solution of Eq. C1).

        With x = tau_d - r and a = omega_f T, the double pole gives
        x(T) = e^{-a} [(1 + a) x + T x'],  x'(T) = e^{-a} [-omega_f a x + (1 - a) x'].
        """
        w, r = self._per_row(bandwidth), self._per_row(reference)
        T = self.control_period
        a = w * T
        decay = np.exp(-a)  # NumPy's exp (a compiled exp may differ in the last bit)
        target, rate = np.empty(self.target.shape), np.empty(self.rate.shape)
        prefilter_step(r, w, a, decay, T, self.target, self.rate, target, rate)
        self.target, self.rate = target, rate

    def _per_row(self, value: np.ndarray | float) -> np.ndarray:
        """``value`` as a float (N,) array (a scalar or a (1,) array is broadcast)."""
        value = np.asarray(value, dtype=np.float64)
        if value.shape != self.target.shape:
            value = np.broadcast_to(value, self.target.shape)
        return value


@njit(cache=True, error_model="numpy")
def prefilter_acceleration(reference, bandwidth, target, rate, out):
    """tau_d'' = omega_f^2 (r - tau_d) - 2 omega_f tau_d' of Eq. (C1) for every row into
    ``out`` (N,), in NumPy's order of operations."""
    for i in range(out.shape[0]):
        w = bandwidth[i]
        out[i] = w * w * (reference[i] - target[i]) - 2.0 * w * rate[i]


@njit(cache=True, error_model="numpy")
def prefilter_step(reference, bandwidth, a, decay, T, target, rate, next_target, next_rate):
    """One exact period of Eq. (C1) for every row (see :meth:`ReferencePrefilter.step`) into
    ``next_target`` and ``next_rate`` (N,), given a = omega_f T and decay = e^{-a}, in NumPy's
    order of operations."""
    for i in range(target.shape[0]):
        x = target[i] - reference[i]
        v = rate[i]
        next_target[i] = reference[i] + decay[i] * ((1.0 + a[i]) * x + T * v)
        next_rate[i] = decay[i] * (-bandwidth[i] * a[i] * x + (1.0 - a[i]) * v)


def settling_time(bandwidth: float) -> float:
    """Time [s] for the prefilter's step response to enter the 2 % band."""
    return SETTLING_FACTOR / bandwidth
