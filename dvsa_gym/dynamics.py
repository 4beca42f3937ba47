"""Linear two-mass dynamics of the DVSA and their exact zero-order-hold discretization.

Pure functions of (state, input, params), batched over a leading axis; no Gymnasium here.
The equations are derived in ``docs/model.md``:

- Eq. (M1) motor side   J_m th_m'' + B_m w_m = u_ms - K z_1 / N,
- Eq. (M2) load side    J_n th_l'' + B_n w_l + K_e (th_l - th_c) = K z_1 + d_l,
- Eq. (M3) output       tau = K z_1,  z_1 = th_m / N - th_l,
- Eq. (M4) ZOH          x[k+1] = A_d x[k] + B_d w[k],
                         exp([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]],
- Eq. (M5) strict-feedback coefficients theta_0 ... theta_4.

Notation: state x = [th_m, w_m, th_l, w_l] (rad, rad/s; motor angle on the motor side of the
gearbox), input w = [u_ms, d_l, th_c] with u_ms the total motor-side torque (motor torque +
friction + d_m) [Nm], d_l the load disturbance [Nm] and th_c the environment's rest angle [rad].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from types import SimpleNamespace

import numpy as np
import scipy.linalg

from dvsa_gym import kernels
from dvsa_gym.params import DVSAParams

STATE_DIM = 4
INPUT_DIM = 3
TH_M, W_M, TH_L, W_L = range(STATE_DIM)
U_MS, D_L, TH_C = range(INPUT_DIM)


def load_side(params: DVSAParams, contact: np.ndarray | bool) -> tuple:
    """(J_n, B_n, K_e) of Eq. (M2): J_l + J_e, B_l + B_e, K_e in contact; J_l, B_l, 0 free."""
    contact = np.asarray(contact, dtype=bool)
    inertia = params.load_inertia + np.where(contact, params.env_inertia, 0.0)
    damping = params.load_damping + np.where(contact, params.env_damping, 0.0)
    env_stiffness = np.where(contact, params.env_stiffness, 0.0)
    return inertia, damping, env_stiffness


def continuous_matrices(
    params: DVSAParams, stiffness: np.ndarray, contact: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A (..., 4, 4) and B (..., 4, 3) of Eqs. (M1)-(M2) for stiffness K [Nm/rad] and contact."""
    stiffness = np.asarray(stiffness, dtype=float)
    contact = np.broadcast_to(np.asarray(contact, dtype=bool), stiffness.shape)
    J_m, B_m, N = params.motor_inertia, params.motor_damping, params.gear_ratio
    J_n, B_n, K_e = load_side(params, contact)
    K = stiffness
    A = np.zeros(stiffness.shape + (STATE_DIM, STATE_DIM))
    B = np.zeros(stiffness.shape + (STATE_DIM, INPUT_DIM))
    A[..., TH_M, W_M] = 1.0
    A[..., W_M, TH_M] = -K / (N * N * J_m)
    A[..., W_M, W_M] = -B_m / J_m
    A[..., W_M, TH_L] = K / (N * J_m)
    A[..., TH_L, W_L] = 1.0
    A[..., W_L, TH_M] = K / (N * J_n)
    A[..., W_L, TH_L] = -(K + K_e) / J_n
    A[..., W_L, W_L] = -B_n / J_n
    B[..., W_M, U_MS] = 1.0 / J_m
    B[..., W_L, D_L] = 1.0 / J_n
    B[..., W_L, TH_C] = K_e / J_n
    return A, B


PLANT_FIELDS = (
    "motor_inertia",
    "motor_damping",
    "gear_ratio",
    "load_inertia",
    "load_damping",
    "env_inertia",
    "env_damping",
    "env_stiffness",
)
"""The parameters that :func:`continuous_matrices` reads."""


def plant_matrices(
    plants: Sequence[DVSAParams], stiffness: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A (R, 2, S, 4, 4) and B (R, 2, S, 4, 3) of Eqs. (M1)-(M2) for R parameter sets at once:
    plant r with stiffness ``stiffness[r]`` (R, S) [Nm/rad], free (0) and in contact (1).

    The same element-wise arithmetic as :func:`continuous_matrices` on each plant (so the
    same numbers), with each parameter an (R, 1, 1) array.
    """
    stiffness = np.asarray(stiffness, dtype=float)
    columns = {
        name: np.array([getattr(p, name) for p in plants], dtype=float)[:, None, None]
        for name in PLANT_FIELDS
    }
    contact = np.array([False, True])[:, None]
    shape = (stiffness.shape[0], 2, stiffness.shape[1])
    return continuous_matrices(
        SimpleNamespace(**columns), np.broadcast_to(stiffness[:, None, :], shape), contact
    )


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization, Eq. (M4), batched over leading axes (SciPy expm)."""
    n, m = A.shape[-1], B.shape[-1]
    M = np.zeros(A.shape[:-2] + (n + m, n + m))
    M[..., :n, :n] = A * dt
    M[..., :n, n:] = B * dt
    E = scipy.linalg.expm(M)
    return E[..., :n, :n], E[..., :n, n:]


def zoh_modes(A: np.ndarray, B: np.ndarray, dt: float, out: np.ndarray | None = None) -> np.ndarray:
    """Eq. (M4) for many plants at once: [A_d | B_d] (..., G, 4, 7) of A (..., G, 4, 4) and
    B (..., G, 4, 3), where the last leading axis G holds the modes of one plant.

    :func:`dvsa_gym.kernels.zoh_transitions` (a batched, balanced degree-7 Pade
    scaling-and-squaring in compiled loops, no BLAS) computes each plant's modes on their own,
    so a plant's matrices do not depend on the others in the batch; they agree with
    :func:`zoh` (SciPy's ``expm``) to rounding (``tests/test_dynamics.py``: 1e-12 relative).
    ``out``, if given, is a C-contiguous float64 array of the result's shape to fill.
    """
    group = A.shape[-3]
    shape = A.shape[:-2] + (STATE_DIM, STATE_DIM + INPUT_DIM)
    if out is None:
        out = np.empty(shape)
    elif out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float64 array of shape {shape}")
    kernels.zoh_transitions(
        np.ascontiguousarray(A, dtype=float).reshape(-1, STATE_DIM, STATE_DIM),
        np.ascontiguousarray(B, dtype=float).reshape(-1, STATE_DIM, INPUT_DIM),
        float(dt),
        group,
        out.reshape(-1, STATE_DIM, STATE_DIM + INPUT_DIM),
    )
    return out


def stage_stiffness(params: DVSAParams) -> np.ndarray:
    """Stiffness of every mode stage [Nm/rad]: the levels, then each ordered switch a -> b.

    During a switch a -> b the stiffness moves linearly in time from K_a to K_b (docs/model.md,
    decision D5), approximated by ``switch_stages`` piecewise-constant stages; stage j of S uses
    the midpoint K_a + (j + 1/2)/S (K_b - K_a).
    """
    K = np.asarray(params.level_stiffness)
    S = params.switch_stages
    values = [K]
    for a, b in switch_pairs(params.num_levels):
        frac = (np.arange(S) + 0.5) / S
        values.append(K[a] + frac * (K[b] - K[a]))
    return np.concatenate(values)


def stage_stiffness_rows(level_stiffness: np.ndarray, switch_stages: int) -> np.ndarray:
    """:func:`stage_stiffness` of R parameter sets at once, from their level stiffnesses
    (R, L) [Nm/rad]: (R, L + L (L - 1) S), the same arithmetic (so the same numbers)."""
    K = np.asarray(level_stiffness, dtype=float)
    S = switch_stages
    frac = (np.arange(S) + 0.5) / S
    values = [K]
    for a, b in switch_pairs(K.shape[1]):
        values.append(K[:, a, None] + frac * (K[:, b, None] - K[:, a, None]))
    return np.concatenate(values, axis=1)


def switch_pairs(num_levels: int) -> list[tuple[int, int]]:
    """Ordered pairs (a, b), a != b, in the order used by :func:`dvsa_gym.kernels.stage_index`."""
    return [(a, b) for a in range(num_levels) for b in range(num_levels) if a != b]


@dataclass(frozen=True)
class DiscreteModel:
    """ZOH matrices for every (contact, stage) mode of one parameter set at one period dt."""

    dt: float
    stiffness: np.ndarray
    """(num_stages_total,) K of each stage [Nm/rad]."""
    A_d: np.ndarray
    """(2, num_stages_total, 4, 4): [free, contact] x stage."""
    B_d: np.ndarray
    """(2, num_stages_total, 4, 3)."""


@lru_cache(maxsize=64)
def discretize(params: DVSAParams, dt: float) -> DiscreteModel:
    """All ZOH matrices of ``params`` at period ``dt`` (cached per frozen parameter set)."""
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 seconds, got {dt!r}")
    K = stage_stiffness(params)
    contact = np.array([False, True])[:, None]
    A, B = continuous_matrices(params, np.broadcast_to(K, (2, K.size)), contact)
    A_d, B_d = zoh(A, B, dt)
    for array in (K, A_d, B_d):
        array.setflags(write=False)
    return DiscreteModel(dt=dt, stiffness=K, A_d=A_d, B_d=B_d)


def joint_torque(state: np.ndarray, stiffness: np.ndarray, gear_ratio: float) -> np.ndarray:
    """tau = K (th_m / N - th_l), Eq. (M3) [Nm]."""
    return stiffness * deflection(state, gear_ratio)


def deflection(state: np.ndarray, gear_ratio: float) -> np.ndarray:
    """z_1 = th_m / N - th_l [rad], Eq. (M3)."""
    return state[..., TH_M] / gear_ratio - state[..., TH_L]


def deflection_rate(state: np.ndarray, gear_ratio: float) -> np.ndarray:
    """z_2 = w_m / N - w_l [rad/s]."""
    return state[..., W_M] / gear_ratio - state[..., W_L]


def derivative(
    state: np.ndarray, inputs: np.ndarray, params: DVSAParams, stiffness, contact
) -> np.ndarray:
    """x' = A x + B w of Eqs. (M1)-(M2) (used for reference solutions and checks)."""
    A, B = continuous_matrices(params, np.asarray(stiffness, dtype=float), contact)
    return np.einsum("...ij,...j->...i", A, state) + np.einsum("...ij,...j->...i", B, inputs)


@dataclass(frozen=True)
class StrictFeedbackCoefficients:
    """theta of Eq. (M5): theta_0 z_2' = u_ms - theta_1 z_1 - theta_2 z_2 + theta_3 x_2
    + theta_4 (x_1 - th_c) + Delta,  with Delta = -theta_0 d_l / J_n.

    x_1 = th_l, x_2 = w_l; units: theta_0 [kg m^2], theta_1 [Nm/rad], theta_2 and theta_3
    [Nm s/rad], theta_4 [Nm/rad].
    """

    theta_0: np.ndarray
    theta_1: np.ndarray
    theta_2: np.ndarray
    theta_3: np.ndarray
    theta_4: np.ndarray
    load_inertia: np.ndarray
    """J_n [kg m^2], needed for the disturbance term Delta."""

    def as_array(self) -> np.ndarray:
        """[theta_0, ..., theta_4] stacked on the last axis."""
        return np.stack(
            np.broadcast_arrays(
                self.theta_0, self.theta_1, self.theta_2, self.theta_3, self.theta_4
            ),
            axis=-1,
        )


def strict_feedback_coefficients(
    params: DVSAParams, stiffness, contact
) -> StrictFeedbackCoefficients:
    """Eq. (M5) coefficients for stiffness K [Nm/rad] and the contact case."""
    K = np.asarray(stiffness, dtype=float)
    J_m, B_m, N = params.motor_inertia, params.motor_damping, params.gear_ratio
    J_n, B_n, K_e = load_side(params, contact)
    theta_0 = N * J_m
    return StrictFeedbackCoefficients(
        theta_0=np.broadcast_to(theta_0, K.shape),
        theta_1=K * (1.0 / N + theta_0 / J_n),
        theta_2=np.broadcast_to(N * B_m, K.shape),
        theta_3=theta_0 * B_n / J_n - N * B_m,
        theta_4=theta_0 * K_e / J_n,
        load_inertia=J_n,
    )


def strict_feedback_deflection_acceleration(
    state: np.ndarray,
    inputs: np.ndarray,
    params: DVSAParams,
    stiffness,
    contact,
) -> np.ndarray:
    """z_2' from Eq. (M5): (u_ms - th1 z1 - th2 z2 + th3 w_l + th4 (th_l - th_c) + Delta)/th0."""
    c = strict_feedback_coefficients(params, stiffness, contact)
    N = params.gear_ratio
    z1, z2 = deflection(state, N), deflection_rate(state, N)
    disturbance = -c.theta_0 * inputs[..., D_L] / c.load_inertia
    env_term = c.theta_4 * (state[..., TH_L] - inputs[..., TH_C])
    rhs = (
        inputs[..., U_MS]
        - c.theta_1 * z1
        - c.theta_2 * z2
        + c.theta_3 * state[..., W_L]
        + env_term
        + disturbance
    )
    return rhs / c.theta_0


def mechanical_energy(
    state: np.ndarray, params: DVSAParams, stiffness, contact, contact_angle=0.0
) -> np.ndarray:
    """Kinetic + elastic energy [J]: J_m w_m^2/2 + J_n w_l^2/2 + K z_1^2/2 + K_e (th_l-th_c)^2/2."""
    J_n, _, K_e = load_side(params, contact)
    z1 = deflection(state, params.gear_ratio)
    return (
        0.5 * params.motor_inertia * state[..., W_M] ** 2
        + 0.5 * J_n * state[..., W_L] ** 2
        + 0.5 * np.asarray(stiffness) * z1**2
        + 0.5 * K_e * (state[..., TH_L] - contact_angle) ** 2
    )
