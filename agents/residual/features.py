"""The agent's observation, Eq. (RL2): scaled features of the env observation and of the base
controller's state (docs/residual.md)."""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from agents.classical.arc import ESTIMATES
from agents.classical.controller import SWITCH, UNLOAD
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams

if TYPE_CHECKING:
    from agents.residual.config import ResidualConfig

PREVIOUS_ACTION = "previous residual action"
"""Entry 17 of Eq. (RL2): the agent's last action a."""
APPLIED_FEATURE = "previous applied residual"
"""Entry 17 with ``ResidualConfig.observe_applied``: a_applied of the last control period."""


FEATURE_NAMES = (
    "torque_ref / 5 Nm",
    "preview(+1 ms) - torque_ref [Nm]",
    "preview(+2 ms) - torque_ref [Nm]",
    "preview(+5 ms) - torque_ref [Nm]",
    "preview(+20 ms) - torque_ref [Nm]",
    "torque error (ref - measured) [Nm]",
    "measured torque / 5 Nm",
    "torque rate K^ z_2 / 1000 Nm/s",
    "motor velocity / 100 rad/s",
    "load velocity / 10 rad/s",
    "level 0",
    "level 1",
    "level 2",
    "level 3",
    "switch requested (0/1)",
    "switch progress",
    "base command u_base / tau_max",
    PREVIOUS_ACTION,
    "base target - measured torque [Nm]",
    "base phase: unloading (0/1)",
    "base phase: switching (0/1)",
    "u_base / tau_max at level 0 (else 0)",
    "u_base / tau_max at level 1 (else 0)",
    "u_base / tau_max at level 2 (else 0)",
    "u_base / tau_max at level 3 (else 0)",
)
"""The agent's observation (Eq. RL2), each entry clipped to [-10, 10]."""

LOWPASS_FEATURE = "residual low-pass m of Eq. (RL4)"
"""The 26th entry, present only with the high-pass on (``residual_highpass`` > 0)."""
NOISE_FEATURE = "measured deflection noise, Eq. (RL9) / 2 urad"
"""The last entry, present only with ``observe_noise``: the sensor noise the controller
measures on its deflection reading (:class:`NoiseEstimate`)."""
NOISE_UNIT = 2.0e-6
"""[rad] the scale of :data:`NOISE_FEATURE`: the realistic preset's deflection noise sigma."""
NOISE_TIME_CONSTANT = 0.01
"""tau_n [s] of Eq. (RL9): the averaging time of the noise estimate."""
NOISE_TAPS = (1.0, -3.0, 3.0, -1.0)
"""The third difference of Eq. (RL9), newest sample first; it cancels any quadratic in time."""
NOISE_GAIN = sum(c * c for c in NOISE_TAPS)
"""sum(c^2) = 20: the variance the third difference gives white noise of unit variance."""


ESTIMATE_FEATURES = tuple(
    f"arc estimate {name}: (estimate - initial) / range, Eq. (RL12)" for name in ESTIMATES
)
"""The last entries, present only with ``observe_estimates``: ``arc``'s adapted vartheta^
(:data:`agents.classical.arc.ESTIMATES`, in that order) relative to its start, per unit of its
projection range."""


def base_estimates(base: Any) -> np.ndarray:
    """Eq. (RL12): (vartheta^ - vartheta^(0)) / (vartheta_max - vartheta_min) of an ``arc``
    base, (N, 6); a zero range (an entry that is not adapted) gives 0."""
    span = np.where(base.range > 0.0, base.range, 1.0)
    return (base.estimates - base.initial) / span


HISTORY_LAGS = (1, 2, 4, 8, 16, 32, 64, 128)
"""L of Eq. (RL13) [control periods]: how long ago each remembered reading was taken (0.1 to
12.8 ms at 10 kHz), doubling so that a few entries span the ~10 ms in which a plant or a noise
level shows."""
HISTORY_FEATURES = (
    *(f"torque error {lag} periods ago [Nm], Eq. (RL13)" for lag in HISTORY_LAGS),
    *(f"u_base / tau_max {lag} periods ago, Eq. (RL13)" for lag in HISTORY_LAGS),
)
"""The last entries, present only with ``observe_history``: entries 5 and 16 of Eq. (RL2) as
they were :data:`HISTORY_LAGS` control periods ago (before a row's first period: its first
values)."""


class ReadingHistory:
    """Eq. (RL13), per row: the torque error r - tau_meas (entry 5 of Eq. RL2) and the base
    command u_base / tau_max (entry 16) of the last max(:data:`HISTORY_LAGS`) control periods,
    in a ring; :attr:`value` holds them :data:`HISTORY_LAGS` periods back (docs/residual.md,
    Eq. RL13). Before a row has had that many periods, the missing past is its first values.

    Call :meth:`update` once per control period, after the base controller has acted on the
    reading, and :meth:`reset_rows` where an episode starts (before its first :meth:`update`).
    """

    def __init__(self, num_envs: int, layout: ObservationLayout, motor_torque_limit: float):
        self._columns = (layout.torque_ref, layout.torque)
        self._torque_limit = float(motor_torque_limit)
        self._lags = np.asarray(HISTORY_LAGS, dtype=np.int64)
        self.ring = np.zeros((num_envs, max(HISTORY_LAGS) + 1, 2))
        """(error, u_base / tau_max) of each row's latest periods, newest at ``count % size``."""
        self.count = np.zeros(num_envs, dtype=np.int64)
        """Periods taken since the row's episode started."""
        self.value = np.zeros((num_envs, len(HISTORY_FEATURES)))
        """The entries of :data:`HISTORY_FEATURES` after the latest update."""

    def reset_rows(self, mask: np.ndarray | None = None) -> None:
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.count[rows] = 0
        self.value[rows] = 0.0

    def update(
        self, obs: np.ndarray, base_command: np.ndarray, mask: np.ndarray | None = None
    ) -> None:
        """Take this period's reading and base command [Nm] of every row (or of ``mask``)."""
        rows = np.ones(obs.shape[0], dtype=bool) if mask is None else np.asarray(mask, bool)
        ref, torque = self._columns
        update_history(
            np.asarray(obs[:, ref] - obs[:, torque], dtype=np.float64),
            np.asarray(base_command, dtype=np.float64) / self._torque_limit,
            rows,
            self._lags,
            self.ring,
            self.count,
            self.value,
        )


@njit(cache=True, error_model="numpy")
def update_history(error, command, rows, lags, ring, count, value):
    """One period of Eq. (RL13) for the ``rows`` (N,) bool of :class:`ReadingHistory`'s
    arrays, in place."""
    size = ring.shape[1]
    num_lags = lags.shape[0]
    for i in range(error.shape[0]):
        if not rows[i]:
            continue
        n = count[i]
        if n == 0:  # the missing past is the first reading
            for k in range(size):
                ring[i, k, 0] = error[i]
                ring[i, k, 1] = command[i]
        else:
            ring[i, n % size, 0] = error[i]
            ring[i, n % size, 1] = command[i]
        for j in range(num_lags):
            past = (n - lags[j]) % size
            value[i, j] = ring[i, past, 0]
            value[i, num_lags + j] = ring[i, past, 1]
        count[i] = n + 1


PREVIEW_OFF = " (off: 0)"
"""Appended to the names of the preview entries when ``preview`` is off."""


def feature_names(config: ResidualConfig) -> tuple[str, ...]:
    """The agent's observation entries for ``config`` (Eq. RL2)."""
    names = FEATURE_NAMES
    if not config.preview:
        names = tuple(
            name + PREVIEW_OFF if 1 <= k <= NUM_PREVIEW else name for k, name in enumerate(names)
        )
    if config.observe_applied:
        names = tuple(APPLIED_FEATURE if name == PREVIOUS_ACTION else name for name in names)
    if config.residual_highpass > 0:
        names = (*names, LOWPASS_FEATURE)
    if config.observe_noise:
        names = (*names, NOISE_FEATURE)
    if config.observe_estimates:
        names = (*names, *ESTIMATE_FEATURES)
    return (*names, *HISTORY_FEATURES) if config.observe_history else names


class NoiseEstimate:
    """Eq. (RL9), per row: the standard deviation of the noise on the measured deflection z_1,
    from the readings alone (docs/residual.md, Eq. RL9).

    e_k = z_k - 3 z_(k-1) + 3 z_(k-2) - z_(k-3) cancels the motion (any quadratic in time) and
    passes white noise of sigma with variance 20 sigma^2; v is e^2 averaged over tau_n by a
    first-order filter with weight beta = T / tau_n, bias-corrected as Adam's moments are (so
    the estimate is the plain mean of e^2 over a row's first readings):
    sigma_hat = sqrt(v / (20 (1 - (1 - beta)^n))) over the n differences so far (0 before the
    first). The observation's entry is sigma_hat / :data:`NOISE_UNIT`.

    Call :meth:`update` once per control period with the observation, and :meth:`reset_rows`
    where an episode starts (before its first :meth:`update`).
    """

    def __init__(self, num_envs: int, control_period: float, column: int) -> None:
        self.beta = control_period / NOISE_TIME_CONSTANT
        self._column = column
        self.history = np.zeros((num_envs, len(NOISE_TAPS) - 1))
        """z_(k-1), z_(k-2), z_(k-3) of each row."""
        self.readings = np.zeros(num_envs, dtype=np.int64)
        self.mean_square = np.zeros(num_envs)
        """v of Eq. (RL9)."""
        self.value = np.zeros(num_envs)
        """sigma_hat / NOISE_UNIT after the latest update."""

    def reset_rows(self, mask: np.ndarray | None = None) -> None:
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.history[rows] = 0.0
        self.readings[rows] = 0
        self.mean_square[rows] = 0.0
        self.value[rows] = 0.0

    def update(self, obs: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Take this period's reading of every row (or of the rows in ``mask``) from ``obs``."""
        rows = np.ones(obs.shape[0], dtype=bool) if mask is None else np.asarray(mask, bool)
        update_noise(
            np.ascontiguousarray(obs[:, self._column], dtype=np.float64),
            rows,
            self.beta,
            self.history,
            self.readings,
            self.mean_square,
            self.value,
        )


@njit(cache=True, error_model="numpy")
def update_noise(reading, rows, beta, history, readings, mean_square, value):
    """One reading of Eq. (RL9) for the ``rows`` (N,) bool of :class:`NoiseEstimate`'s arrays,
    in place."""
    taps = len(NOISE_TAPS) - 1
    for i in range(reading.shape[0]):
        if not rows[i]:
            continue
        z = reading[i]
        n = readings[i]
        if n >= taps:  # a full third difference
            e = NOISE_TAPS[0] * z
            for j in range(taps):
                e += NOISE_TAPS[j + 1] * history[i, j]
            count = n - taps + 1
            mean_square[i] += beta * (e * e - mean_square[i])
            unbiased = mean_square[i] / (1.0 - (1.0 - beta) ** count)
            value[i] = math.sqrt(unbiased / NOISE_GAIN) / NOISE_UNIT
        for j in range(taps - 1, 0, -1):
            history[i, j] = history[i, j - 1]
        history[i, 0] = z
        readings[i] = n + 1


def features(
    obs: np.ndarray,
    base_command: np.ndarray,
    previous_action: np.ndarray,
    params: DVSAParams,
    layout: ObservationLayout,
    base: Any = None,
    lowpass: np.ndarray | None = None,
    level_stiffness: np.ndarray | None = None,
    preview: bool = True,
    noise: np.ndarray | None = None,
    estimates: np.ndarray | None = None,
    history: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. (RL2): the agent's scaled observation (N, 25) from the env observation (N, 13) and
    the base controller's own state (its prefiltered torque target and supervisor phase); with
    ``lowpass`` (the high-pass on), m of Eq. (RL4) is a 26th entry; with ``noise`` (the
    :attr:`NoiseEstimate.value` of ``observe_noise``) the noise estimate of Eq. (RL9) is the
    next; with ``estimates`` (N, 6) (:func:`base_estimates`, ``observe_estimates``) the six
    entries of Eq. (RL12) are next; with ``history`` (N, 16) (:attr:`ReadingHistory.value`,
    ``observe_history``) the entries of Eq. (RL13) are the last, each clipped as the others
    are; with ``preview`` False the
    preview entries 1-4 are 0 (``ResidualConfig.preview``).
    ``level_stiffness``, if given, is ``np.asarray(params.level_stiffness)`` computed once by
    the caller (it is rebuilt from ``params`` on every call otherwise). One compiled pass,
    :func:`fill_features`."""
    obs = np.asarray(obs, dtype=np.float64)
    n = obs.shape[0]
    extra = (lowpass is not None) + (noise is not None)
    more = 0 if estimates is None else len(ESTIMATE_FEATURES)
    past = 0 if history is None else len(HISTORY_FEATURES)
    out = np.zeros((n, len(FEATURE_NAMES) + extra + more + past), dtype=np.float32)
    if level_stiffness is None:
        level_stiffness = np.asarray(params.level_stiffness, dtype=np.float64)
    has_base = base is not None
    fill_features(
        out,
        obs,
        _columns(layout),
        level_stiffness,
        np.asarray(base_command, dtype=np.float64).reshape(n),
        float(params.motor_torque_limit),
        np.asarray(previous_action, dtype=np.float64).reshape(n),
        has_base,
        base.last_target if has_base else _NO_FLOATS,
        base.phase if has_base else _NO_PHASES,
        _NO_FLOATS if lowpass is None else lowpass,
        bool(preview),
        _NO_FLOATS if noise is None else np.asarray(noise, dtype=np.float64).reshape(n),
    )
    if estimates is not None:
        out[:, len(FEATURE_NAMES) + extra : len(FEATURE_NAMES) + extra + more] = np.clip(
            estimates, -10.0, 10.0
        )
    if history is not None:
        out[:, -past:] = np.clip(history, -10.0, 10.0)
    return out


_NO_FLOATS = np.zeros(0)
_NO_PHASES = np.zeros(0, dtype=np.int8)
"""Stand-ins for the base controller's arrays and m when there are none (one compiled
signature)."""


@functools.lru_cache(maxsize=16)
def _columns(layout: ObservationLayout) -> np.ndarray:
    """The observation columns :func:`fill_features` reads: (torque_ref, first preview, torque,
    deflection rate, motor velocity, load velocity, stiffness level, requested level, switch
    progress)."""
    if layout.num_preview != NUM_PREVIEW:
        raise ValueError(
            f"the residual observation (Eq. RL2) needs {NUM_PREVIEW} preview horizons, got "
            f"{layout.num_preview} ({layout.preview_times})"
        )
    return np.array(
        (
            layout.torque_ref,
            layout.preview.start,
            layout.torque,
            layout.deflection_rate,
            layout.motor_velocity,
            layout.load_velocity,
            layout.stiffness_level,
            layout.requested_level,
            layout.switch_progress,
        ),
        dtype=np.intp,
    )


NUM_PREVIEW = 4
"""Preview horizons in Eq. (RL2) (entries 1-4 of :data:`FEATURE_NAMES`)."""


@njit(cache=True, error_model="numpy")
def fill_features(
    out,
    obs,
    columns,
    level_stiffness,
    base_command,
    motor_torque_limit,
    previous_action,
    has_base,
    last_target,
    phase,
    lowpass,
    preview,
    noise,
):
    """Eq. (RL2) for every row into ``out`` (N, 25 to 27) float32, zero on entry: the entries
    of :data:`FEATURE_NAMES` in their order (the stiffness K^ of the measured level, clipped to
    [0, L - 1], scales the deflection rate; the level one-hot and the per-level base command
    use level min(level, 3)); with ``has_base`` entries 18-20 from the base controller's
    ``last_target`` tau_d and ``phase``; m of Eq. (RL4) from ``lowpass`` as entry 25 when
    it is not empty, then the noise estimate of Eq. (RL9) from ``noise`` when it is not empty;
    the preview entries 1-4 only with ``preview`` (else they stay 0);
    then every entry clipped to [-10, 10]."""
    ref_col, preview_col, torque_col, rate_col = columns[0], columns[1], columns[2], columns[3]
    motor_col, load_col, level_col, requested_col = columns[4], columns[5], columns[6], columns[7]
    progress_col = columns[8]
    top = level_stiffness.shape[0] - 1
    size = out.shape[1]
    for i in range(out.shape[0]):
        ref = obs[i, ref_col]
        torque = obs[i, torque_col]
        level = min(max(int(np.rint(obs[i, level_col])), 0), top)
        out[i, 0] = ref / 5.0
        if preview:
            for k in range(NUM_PREVIEW):
                out[i, 1 + k] = obs[i, preview_col + k] - ref
        out[i, 5] = ref - torque
        out[i, 6] = torque / 5.0
        out[i, 7] = level_stiffness[level] * obs[i, rate_col] / 1000.0
        out[i, 8] = obs[i, motor_col] / 100.0
        out[i, 9] = obs[i, load_col] / 10.0
        out[i, 10 + min(level, 3)] = 1.0
        out[i, 14] = obs[i, requested_col] != obs[i, level_col]
        out[i, 15] = obs[i, progress_col]
        out[i, 16] = base_command[i] / motor_torque_limit
        out[i, 17] = previous_action[i]
        if has_base:
            out[i, 18] = last_target[i] - torque
            out[i, 19] = phase[i] == UNLOAD
            out[i, 20] = phase[i] == SWITCH
        for k in range(4):
            out[i, 21 + k] = out[i, 10 + k] * out[i, 16]
        k = len(FEATURE_NAMES)
        if lowpass.shape[0] > 0:
            out[i, k] = lowpass[i]
            k += 1
        if noise.shape[0] > 0:
            out[i, k] = noise[i]
        for k in range(size):
            value = out[i, k]
            if value < -10.0:
                out[i, k] = -10.0
            elif value > 10.0:
                out[i, k] = 10.0
