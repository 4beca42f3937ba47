"""Common base of the classical torque controllers: observation parsing, the stiffness-switch
supervisor, the reference prefilter and SB3's ``predict()``.

Controllers know nothing of Gymnasium. They read the env's flat observation through
:class:`dvsa_gym.observation.ObservationLayout` and the *nominal* :class:`DVSAParams` only (never
the simulator's true state or ``info``), and run unchanged on the bare model
(:func:`agents.classical.rollout.simulate`), on the env, or inside a wrapper.

Stiffness switching (docs/controllers.md, "Unloading before a switch"). Each row is in one of
three phases:

- ``TRACK``: the prefilter follows the torque reference. When the requested level differs from
  the current one, the row goes to ``SWITCH`` at once if the measured deflection is well below
  the mechanism's threshold (|z_1| < ``unload_margin`` * threshold), holding the present target;
  otherwise to ``UNLOAD`` (counted in :attr:`Controller.unload_events`).
- ``UNLOAD``: the prefilter's input is 0 Nm, so the target falls smoothly to zero (trimmed by
  a slow integral of the measured torque, :data:`UNLOAD_TRIM_RATE`); once
  |z_1| < ``unload_margin`` * threshold the row goes to ``SWITCH``.
- ``SWITCH``: the level request is sent (only while |z_1| is below the margin, so it is never
  refused); the target is held while the switch runs (switch progress > 0); when the new level
  is reached the row returns to ``TRACK``: the prefilter restarts at the measured torque (the
  last stage change of a loaded switch moves the torque abruptly) and resumes the reference
  smoothly from there.

During a switch the nominal stiffness of the current stage (the same stage the sensor uses to
infer the torque) is the scheduling variable: gains are interpolated in log K between levels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from numba import njit

from agents.classical.prefilter import ReferencePrefilter
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams

TRACK, UNLOAD, SWITCH = 0, 1, 2
"""Supervisor phases of a row (see the module docstring)."""

UNLOAD_TRIM_RATE = 10.0
"""k_u [1/s]: while unloading, the unload target is trimmed by -k_u * (measured torque) per
second, so that a controller left with a steady-state error (plain DRC under a motor-side
disturbance) still reaches zero torque; 1/k_u = 0.1 s is slower than every designed loop, so
the trim does not interact with their own integral action."""

UNLOAD_MARGIN = 0.5
"""Fraction of ``switch_deflection_threshold`` below which a request is sent: our choice, so the
deflection noise (2e-6 rad) and one period of deflection rate (|z_2| T) cannot push the true
deflection over the threshold (4.4e-4 rad of margin) between measurement and the mechanism's
check."""


SWITCH_RATE_FRACTION = 0.5
"""Fraction of ``switch_deflection_threshold`` that the deflection may travel during the first
stage of a switch (``switch_duration / switch_stages``, 10 ms) at the measured rate: a request
is sent only while also |z_2| < SWITCH_RATE_FRACTION * threshold / stage time (0.044 rad/s
with the paper preset). Our choice (docs/model.md, decision D7): the mechanism checks the
deflection only, so a deflection passing through zero mid-swing would pass its check; this
keeps every supervisor from starting a switch during an oscillation (at Fig. 8's 48 Hz,
+/- 24 Nm limit cycle |z_2| is 35 rad/s at the zero crossing), while a joint at rest or
holding a load (|z_2| = noise, 1e-3 rad/s) switches as before."""


@dataclass
class Signals:
    """What a control law sees in one period, arrays of shape (N,), SI units.

    Built by :meth:`Controller.act` from the observation and the nominal parameters.
    """

    torque: np.ndarray
    """Measured joint torque tau^ = K^ z_1 [Nm] (nominal stiffness x measured deflection)."""
    deflection: np.ndarray
    """Measured z_1 [rad]."""
    deflection_rate: np.ndarray
    """Measured z_2 = w_m / N - w_l [rad/s]."""
    motor_velocity: np.ndarray
    """Measured w_m [rad/s]."""
    load_velocity: np.ndarray
    """Measured w_l = x_2 [rad/s]."""
    stiffness: np.ndarray
    """K^ [Nm/rad], nominal stiffness of the current level or switch stage."""
    target: np.ndarray
    """tau_d [Nm], prefiltered torque target (Eq. C1)."""
    target_rate: np.ndarray
    """tau_d' [Nm/s]."""
    target_acceleration: np.ndarray
    """tau_d'' [Nm/s^2]."""
    switching: np.ndarray
    """True while a stiffness switch runs (switch progress > 0)."""


class Controller:
    """Base class: batched over N rows; subclasses implement :meth:`_law`.

    Args:
        params: nominal parameters (the only model knowledge a controller has).
        control_period: T [s] between calls of :meth:`act`.
        layout: index map of the observation (must match the env's ``preview_times``).
    """

    name = "controller"

    def __init__(
        self,
        params: DVSAParams,
        control_period: float,
        layout: ObservationLayout | None = None,
    ) -> None:
        if not (np.isfinite(control_period) and control_period > 0):
            raise ValueError(
                f"control_period must be a finite number > 0 s, got {control_period!r}"
            )
        self.params = params
        self.control_period = float(control_period)
        self.layout = layout if layout is not None else ObservationLayout()
        self.level_stiffness = np.asarray(params.level_stiffness, dtype=float)
        self.motor_torque_limit = float(params.motor_torque_limit)
        self.num_envs = 0
        self.reset(1)

    # ------------------------------------------------------------------ state
    def reset(self, num_envs: int) -> None:
        """Forget everything (integrators, prefilter, supervisor) and size the state for N rows."""
        if not (isinstance(num_envs, int | np.integer) and num_envs >= 1):
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        n = int(num_envs)
        self.num_envs = n
        self.prefilter = ReferencePrefilter(self.control_period, n)
        self.phase = np.full(n, TRACK, dtype=np.int8)
        """Supervisor phase of each row (TRACK, UNLOAD, SWITCH)."""
        self.switch_target = np.zeros(n, dtype=np.intp)
        """Level requested when the row entered SWITCH."""
        self.hold_target = np.zeros(n)
        """Prefilter input [Nm] while unloading or switching."""
        self.unload_events = np.zeros(n, dtype=np.int64)
        """Times each row had to unload before a switch (since the last reset)."""
        self.switch_events = np.zeros(n, dtype=np.int64)
        """Stiffness switches each row started (since the last reset)."""
        self._started = np.zeros(n, dtype=bool)
        self._resume = np.zeros(n, dtype=bool)
        self._allocate(n)

    def reset_rows(self, mask: np.ndarray) -> None:
        """Reset the rows selected by the boolean ``mask`` (N,) as at the start of an episode."""
        mask = np.asarray(mask, dtype=bool).reshape(self.num_envs)
        self.phase[mask] = TRACK
        self.hold_target[mask] = 0.0
        self.unload_events[mask] = 0
        self.switch_events[mask] = 0
        self._started[mask] = False
        self._resume[mask] = False
        self._reset_rows(mask)

    def act_rows(self, obs: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`act` for the rows of the boolean ``rows`` (N,) alone: one control period for
        them, while every other row's state stays as it was (their entries of the returned
        command and level are to be discarded). What an env needs that starts some rows over
        after the others have had their period: acting on every row again would give those a
        second period on the same reading (their integrators and estimates would advance
        twice).

        The rows' state is every per-row array (first dimension N) of the controller and of its
        prefilter, as it is before the call."""
        keep = ~np.asarray(rows, dtype=bool).reshape(self.num_envs)
        saved = [
            (owner, name, value.copy())
            for owner in (self, self.prefilter)
            for name, value in vars(owner).items()
            if isinstance(value, np.ndarray) and value.ndim >= 1 and len(value) == self.num_envs
        ]
        result = self.act(obs)
        for owner, name, before in saved:
            getattr(owner, name)[keep] = before[keep]
        return result

    def _allocate(self, num_envs: int) -> None:
        """Create the subclass's per-row state (called by :meth:`reset`)."""

    def _reset_rows(self, mask: np.ndarray) -> None:
        """Clear the subclass's per-row state in ``mask``."""

    # ------------------------------------------------------------------ subclass hooks
    def _prefilter_bandwidth(self, stiffness: np.ndarray) -> np.ndarray:
        """omega_f [rad/s] of each row for scheduling stiffness K^ (N,)."""
        raise NotImplementedError

    def _law(self, s: Signals) -> np.ndarray:
        """Motor torque u [Nm] (N,) before the motor limit; updates the law's own state."""
        raise NotImplementedError

    # ------------------------------------------------------------------ core
    def _columns(self) -> SimpleNamespace:
        """The column of every entry of ``self.layout`` as plain ints (looked up again only
        when ``layout`` is replaced)."""
        cached = getattr(self, "_column_cache", None)
        if cached is None or cached[0] is not self.layout:
            cached = self._column_cache = (self.layout, _observation_columns(self.layout))
        return cached[1]

    def check_observation(self, obs: np.ndarray) -> np.ndarray:
        """obs as a float (N, size) array; raises ValueError on a wrong shape, NaN/inf or a level
        outside [0, num_levels)."""
        obs = np.asarray(obs, dtype=np.float64)
        size = self.layout.size
        if obs.ndim != 2 or obs.shape[1] != size:
            raise ValueError(f"obs must have shape (N, {size}), got {obs.shape}")
        columns = self._columns()
        top = self.params.num_levels - 1
        if observation_is_valid(obs, columns.stiffness_level, columns.requested_level, top):
            return obs  # one compiled pass; the checks below find what is wrong and say it
        if not np.isfinite(obs).all():
            row, col = np.argwhere(~np.isfinite(obs))[0]
            raise ValueError(
                f"obs entry {self.layout.names()[col]!r} (index {col}) of row {row} is "
                f"{obs[row, col]}; every entry must be finite"
            )
        for index in (self.layout.stiffness_level, self.layout.requested_level):
            level = obs[:, index]
            if level.min() < -0.01 or level.max() > top + 0.01:
                raise ValueError(
                    f"obs entry {self.layout.names()[index]!r} must be in [0, {top}], got {level}"
                )
        return obs

    def act(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control period for N rows.

        Args:
            obs: (N, size) observations (:class:`ObservationLayout`).

        Returns:
            (motor torque u [Nm] (N,), within +/- motor_torque_limit; level request (N,) int).
        """
        obs = self.check_observation(obs)
        n = obs.shape[0]
        if n != self.num_envs:
            if self._started.any():
                raise ValueError(
                    f"obs holds {n} rows but the controller runs {self.num_envs}; call "
                    "reset(num_envs) first"
                )
            self.reset(n)
        L = self._columns()
        p = self.params
        reference = obs[:, L.torque_ref]
        progress = obs[:, L.switch_progress]
        deflection = obs[:, L.deflection]
        deflection_rate = obs[:, L.deflection_rate]
        torque = obs[:, L.torque]
        # level and request, switch state, K^ of the level, and whether the supervisor or a
        # (re)start has work in this period, in one compiled pass
        level, requested, switching, K_level, any_switching, supervise, fresh = read_levels(
            obs,
            L.stiffness_level,
            L.requested_level,
            L.switch_progress,
            self.level_stiffness,
            self.phase,
            self._started,
            self._resume,
        )

        # Scheduling stiffness K^: the same stage the sensor uses (dynamics.stage_stiffness).
        if any_switching:
            self.switch_target = np.where(
                switching & (self.phase != SWITCH), requested, self.switch_target
            )
            S = p.switch_stages
            stage = np.minimum(np.floor(progress * S), S - 1)
            K_to = self.level_stiffness[self.switch_target]
            stiffness = np.where(switching, K_level + (stage + 0.5) / S * (K_to - K_level), K_level)
            self._schedule_at = _interpolation(self.level_stiffness, stiffness)
        else:
            stiffness = K_level
            self._schedule_at = (level, None)

        if supervise:
            reference_in = self._supervise(
                reference,
                level,
                requested,
                switching,
                self._quiet(deflection, deflection_rate),
                torque,
            )
            fresh = bool((~self._started | self._resume).any())  # the supervisor may resume
        else:  # every row tracks and nothing is requested: the supervisor has nothing to do
            reference_in = reference

        if fresh:  # bumpless (re)start of the target at the measured torque
            self.prefilter.reset(torque, ~self._started | self._resume)
            self._started[:] = True
            self._resume[:] = False
        bandwidth = self._prefilter_bandwidth(stiffness)
        signals = Signals(
            torque=torque,
            deflection=deflection,
            deflection_rate=deflection_rate,
            motor_velocity=obs[:, L.motor_velocity],
            load_velocity=obs[:, L.load_velocity],
            stiffness=stiffness,
            target=self.prefilter.target.copy(),
            target_rate=self.prefilter.rate.copy(),
            target_acceleration=self.prefilter.acceleration(reference_in, bandwidth),
            switching=switching,
        )
        self.last_target = signals.target
        """tau_d [Nm] (N,) used in the latest period (for logging)."""
        motor = np.asarray(self._law(signals), dtype=np.float64)
        self.prefilter.step(reference_in, bandwidth)
        level_request = np.empty(n, dtype=np.intp)
        limited = np.empty(motor.shape)
        finish_period(
            motor,
            float(self.motor_torque_limit),
            deflection,
            deflection_rate,
            self._margin_deflection,
            self.switch_rate_limit,
            self.phase,
            switching,
            self.switch_target,
            level,
            limited,
            level_request,
        )
        return limited, level_request

    def scheduled(self, table: np.ndarray) -> np.ndarray:
        """Value of a per-level ``table`` ((L,) or (L, N)) for each row in the current period:
        the row's level entry, or during a switch the log-K interpolation at the stage
        stiffness (:func:`schedule`)."""
        table = np.asarray(table)
        index, weight = self._schedule_at
        if table.ndim == 1:
            a = table[index]
            return a if weight is None else a + weight * (table[index + 1] - a)
        rows = np.arange(index.size)
        a = table[index, rows]
        return a if weight is None else a + weight * (table[index + 1, rows] - a)

    @property
    def _margin_deflection(self) -> float:
        return UNLOAD_MARGIN * self.params.switch_deflection_threshold

    @property
    def switch_rate_limit(self) -> float:
        """|z_2| [rad/s] below which a switch may be requested (:data:`SWITCH_RATE_FRACTION`)."""
        p = self.params
        stage_time = p.switch_duration / p.switch_stages
        return SWITCH_RATE_FRACTION * p.switch_deflection_threshold / stage_time

    def _quiet(self, deflection: np.ndarray, deflection_rate: np.ndarray) -> np.ndarray:
        """Rows whose joint may start a switch: |z_1| below the margin and |z_2| below
        :attr:`switch_rate_limit` (unloaded and not swinging through zero)."""
        return (np.abs(deflection) < self._margin_deflection) & (
            np.abs(deflection_rate) < self.switch_rate_limit
        )

    def _supervise(
        self,
        reference: np.ndarray,
        level: np.ndarray,
        requested: np.ndarray,
        switching: np.ndarray,
        free: np.ndarray,
        torque: np.ndarray,
    ) -> np.ndarray:
        """Update the phase of every row; returns the prefilter input [Nm] (N,). ``free``: the
        rows that may start a switch now (:meth:`_quiet`)."""
        phase = self.phase
        # A switch that runs while we were not in SWITCH (e.g. started before a reset).
        adopt = switching & (phase != SWITCH)
        self.hold_target = np.where(adopt, self.prefilter.target, self.hold_target)
        phase = np.where(adopt, SWITCH, phase)

        # SWITCH rows: done when the new level is reached; re-unload if a request could not start.
        idle_switch = (phase == SWITCH) & ~switching
        done = idle_switch & (level == self.switch_target)
        waiting = idle_switch & ~done
        phase = np.where(done, TRACK, phase)
        self._resume = self._resume | done
        self.switch_target = np.where(waiting, requested, self.switch_target)
        withdrawn = waiting & (requested == level)
        phase = np.where(withdrawn, TRACK, phase)
        reload = waiting & ~withdrawn & ~free
        phase = np.where(reload, UNLOAD, phase)
        self.hold_target = np.where(reload, 0.0, self.hold_target)

        # TRACK rows with a new request: switch now when unloaded, else unload first.
        wants = (phase == TRACK) & (requested != level) & ~switching
        direct = wants & free
        unload = wants & ~free
        self.unload_events += unload
        self.hold_target = np.where(direct, self.prefilter.target, self.hold_target)
        self.hold_target = np.where(unload, 0.0, self.hold_target)
        self.switch_target = np.where(direct, requested, self.switch_target)
        phase = np.where(direct, SWITCH, phase)
        phase = np.where(unload, UNLOAD, phase)

        # UNLOAD rows: trim the target; request withdrawn -> TRACK; unloaded -> SWITCH.
        unloading = phase == UNLOAD
        trim = unloading & ~unload  # from the second unloading period on
        self.hold_target = np.where(
            trim, self.hold_target - self.control_period * UNLOAD_TRIM_RATE * torque, 0.0
        ) + np.where(trim, 0.0, self.hold_target)
        phase = np.where(unloading & (requested == level), TRACK, phase)
        ready = unloading & (requested != level) & free
        self.switch_target = np.where(ready, requested, self.switch_target)
        phase = np.where(ready, SWITCH, phase)

        started = (phase == SWITCH) & (self.phase != SWITCH)
        self.switch_events += started
        self.phase = phase.astype(np.int8)
        return np.where(self.phase == TRACK, reference, self.hold_target)

    # ------------------------------------------------------------------ SB3 interface
    def predict(
        self,
        observation: np.ndarray,
        state: object = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[dict[str, np.ndarray], object]:
        """SB3-style ``predict``: the env's Dict action from an observation.

        Args:
            observation: (size,) or (N, size).
            state: ignored (the controller keeps its own state); returned unchanged.
            episode_start: (N,) bool, rows whose episode starts with this observation; their
                integrators, prefilter and supervisor are reset first.
            deterministic: ignored (the controllers are deterministic).

        Returns:
            ({"motor": (N, 1) float32 in [-1, 1] = u / motor_torque_limit,
            "stiffness": (N,) int64}, state); unbatched ((1,), scalar) for a (size,) input.
        """
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        if single:
            obs = obs[None, :]
        if obs.ndim != 2:
            raise ValueError(f"observation must have shape (size,) or (N, size), got {obs.shape}")
        n = obs.shape[0]
        if n != self.num_envs:
            self.reset(n)
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool).reshape(-1)
            if start.size != n:
                raise ValueError(f"episode_start must hold {n} flags, got shape {start.shape}")
            if start.any():
                self.reset_rows(start)
        motor, level = self.act(obs)
        normalized = np.clip(motor / self.motor_torque_limit, -1.0, 1.0).astype(np.float32)
        action = {"motor": normalized[:, None], "stiffness": level.astype(np.int64)}
        if single:
            action = {"motor": action["motor"][0], "stiffness": action["stiffness"][0]}
        return action, state


def _interpolation(level_stiffness: np.ndarray, stiffness: np.ndarray) -> tuple:
    """(lower level index, weight) of K^ between two levels, linear in log K."""
    L = level_stiffness.size
    if L == 1:
        return np.zeros(stiffness.shape, dtype=np.intp), None
    logK = np.log(level_stiffness)
    x = np.log(stiffness)
    lo = np.clip(np.searchsorted(logK, x, side="right") - 1, 0, L - 2)
    w = np.clip((x - logK[lo]) / (logK[lo + 1] - logK[lo]), 0.0, 1.0)
    return lo, w


def schedule(table: np.ndarray, level_stiffness: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """Gain of each row for scheduling stiffness K^ (N,): linear in log K between levels.

    ``table`` has shape (L,) (one value per level) or (L, N) (one per level and row, used to
    evaluate N candidate designs at once); at K^ equal to a level's K the result is that
    level's entry exactly.
    """
    table = np.asarray(table, dtype=float)
    lo, w = _interpolation(np.asarray(level_stiffness, dtype=float), np.asarray(stiffness))
    if table.ndim == 1:
        a = table[lo]
        return a if w is None else a + w * (table[lo + 1] - a)
    rows = np.arange(lo.size)
    a = table[lo, rows]
    return a if w is None else a + w * (table[lo + 1, rows] - a)


def _observation_columns(layout: ObservationLayout) -> SimpleNamespace:
    """The column index of every entry of ``layout`` as plain ints (the layout's properties
    recompute them on every access)."""
    names = (
        "torque_ref", "torque", "deflection", "deflection_rate", "motor_velocity",
        "load_velocity", "stiffness_level", "requested_level", "switch_progress",
    )  # fmt: skip
    return SimpleNamespace(**{name: int(getattr(layout, name)) for name in names})


@njit(cache=True, error_model="numpy")
def observation_is_valid(obs, level_col, requested_col, top):
    """True when ``obs`` (N >= 1 rows) passes :meth:`Controller.check_observation`: every entry
    finite, both level columns within [-0.01, top + 0.01]."""
    if obs.shape[0] == 0:
        return False
    for i in range(obs.shape[0]):
        for j in range(obs.shape[1]):
            if not math.isfinite(obs[i, j]):
                return False
        for col in (level_col, requested_col):
            if obs[i, col] < -0.01 or obs[i, col] > top + 0.01:
                return False
    return True


@njit(cache=True, error_model="numpy")
def read_levels(
    obs, level_col, requested_col, progress_col, level_stiffness, phase, started, resume
):
    """What :meth:`Controller.act` reads first, for every row of a checked ``obs``: (level,
    requested level, switching = switch progress > 0, nominal K of the level, any row
    switching, the supervisor has work (a row switching, with a pending request or not in
    TRACK), a row (re)starts its prefilter (not started, or resuming))."""
    n = obs.shape[0]
    level = np.empty(n, dtype=np.intp)
    requested = np.empty(n, dtype=np.intp)
    switching = np.empty(n, dtype=np.bool_)
    K_level = np.empty(n)
    any_switching = False
    supervise = False
    fresh = False
    for i in range(n):
        level[i] = int(np.rint(obs[i, level_col]))
        requested[i] = int(np.rint(obs[i, requested_col]))
        switching[i] = obs[i, progress_col] > 0.0
        K_level[i] = level_stiffness[level[i]]
        any_switching |= switching[i]
        supervise |= switching[i] or requested[i] != level[i] or phase[i] != TRACK
        fresh |= not started[i] or resume[i]
    return level, requested, switching, K_level, any_switching, supervise, fresh


@njit(cache=True, error_model="numpy")
def finish_period(
    motor,
    limit,
    deflection,
    deflection_rate,
    margin_deflection,
    rate_limit,
    phase,
    switching,
    switch_target,
    level,
    limited,
    level_request,
):
    """The end of :meth:`Controller.act` for every row: the law's ``motor`` torque, a
    non-finite one replaced by 0 (a diverging law commands nothing), within +/- ``limit`` into
    ``limited``; the level request into ``level_request``: the switch target for a row in
    SWITCH whose switch runs or whose joint is quiet (:meth:`Controller._quiet`: |z_1| <
    ``margin_deflection`` and |z_2| < ``rate_limit``), else its level."""
    for i in range(motor.shape[0]):
        u = motor[i] if math.isfinite(motor[i]) else 0.0
        limited[i] = np.minimum(np.maximum(u, -limit), limit)
        quiet = abs(deflection[i]) < margin_deflection and abs(deflection_rate[i]) < rate_limit
        if phase[i] == SWITCH and (switching[i] or quiet):
            level_request[i] = switch_target[i]
        else:
            level_request[i] = level[i]
