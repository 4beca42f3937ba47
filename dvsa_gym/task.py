"""The torque-tracking task for N joints: simulator + scenarios + observation + reward.

This is the batched engine behind both :class:`dvsa_gym.env.DVSATorqueEnv` (N = 1) and
:class:`dvsa_gym.vector_env.DVSATorqueVectorEnv`; it knows nothing of Gymnasium's API. Action
scaling, reward and termination are defined here once and documented in ``docs/env.md``; the
per-step work runs in the compiled kernels :func:`dvsa_gym.kernels.step_episodes` and
:func:`dvsa_gym.kernels.observe_episodes`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dvsa_gym import kernels
from dvsa_gym.generators import RowGenerators
from dvsa_gym.observation import DEFAULT_PREVIEW_TIMES, ObservationLayout
from dvsa_gym.params import (
    DVSAParams,
    NonIdealities,
    check_randomization,
    nonidealities_preset,
    preset,
)
from dvsa_gym.scenarios import (
    GENERATORS,
    MAX_DURATION,
    Scenario,
    ScenarioBatch,
    load_scenario,
)
from dvsa_gym.scenarios.generator import DESCRIPTIONS, draw_tables, generator_arguments
from dvsa_gym.scenarios.kernels import GENERATED_CAPS
from dvsa_gym.simulator import Simulator, per_row

TORQUE_ERROR_SCALE = 1.0
"""tau_s [Nm]: torque error at which the tracking term of the reward saturates at -1."""
EFFORT_WEIGHT = 0.01
"""c_u [-]: weight of the normalized motor effort (u / tau_max)^2 in the reward."""
REFUSAL_WEIGHT = 0.1
"""c_b [-]: penalty for a stiffness request refused under load."""
WORST_STEP_REWARD = -(1.0 + EFFORT_WEIGHT + REFUSAL_WEIGHT)
"""Lower bound of the per-step reward (Eq. R1)."""
TRUTH_KEYS = ("torque", "deflection", "stiffness", "time_s", "torque_ref", "motor_torque")
"""The float entries of ``info``, in the row order of :meth:`Task.truth`."""
WINDOW_STEPS = 1024
"""Control steps of one scenario window (plus the preview horizon): the window restarts at the
current step every ``WINDOW_STEPS`` - 1 steps."""
FILL_CHUNK = 64
"""Window columns sampled ahead at a time (at least 2 are used): the windows are filled up to a
frontier that moves ``FILL_CHUNK`` columns on when the next step would reach it, so a row reset
mid-window samples at most ``FILL_CHUNK`` + preview columns instead of the rest of the window
(``benchmarks/env_speed.py``, the long run). The values are the same for any chunk."""
FILL_ELEMENTS = 65_536
"""A batch of N rows samples max(``FILL_CHUNK``, ``FILL_ELEMENTS`` / N) columns at a time (at
most the window): small batches take whole windows, as each chunk costs a few compiled calls
(about 0.3 µs per step of a single env at 64 columns)."""
CONTROL_PERIOD_RANGE = (1e-5, 1e-2)
"""Allowed control period T [s]: 100 kHz to 100 Hz (docs/env.md). The env's memory grows with
the preview horizon / T, and below 1e-5 s the float64 time grid loses its resolution."""
MAX_SUBSTEPS = 1000
"""Upper bound of ``substeps`` (simulation steps per control period)."""
MAX_PREVIEW_TIME = 0.1
"""Upper bound of a preview horizon [s]."""
MAX_STEPS_PER_EPISODE = 1_000_000
"""Default cap on the control steps of one episode (100 s at 10 kHz; the longest registered
scenario is 10 s). Memory grows with it where whole episodes are recorded (``evaluate.py``
keeps 6 samples per step and row); ``TaskConfig.max_steps_per_episode`` raises it."""
MAX_NUM_ENVS = 1 << 20
"""Upper bound of the rows of one batch (num_envs)."""
MAX_STEPS_LIMIT = 100_000_000
"""The largest cap ``max_steps_per_episode`` accepts."""


def _number_in(field: str, value: object, low: float, high: float) -> float:
    """``value`` as a float in [low, high]; ValueError names ``field``, the value and range."""
    number = isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )
    if not (number and math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{field} must be a finite number in [{low:g}, {high:g}], got {value!r}")
    return float(value)


def _int_in(field: str, value: object, low: int, high: int) -> int:
    number = isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)
    if not (number and low <= value <= high):
        raise ValueError(f"{field} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def episode_steps(duration: float, control_period: float, cap: int, what: str) -> int:
    """Control steps of an episode of ``duration`` s; ValueError naming ``what`` and the cap
    when it has more than ``cap`` (``TaskConfig.max_steps_per_episode``)."""
    steps = max(1, round(duration / control_period))
    if steps > cap:
        raise ValueError(
            f"{what} lasts {duration:g} s = {steps:,} steps at control_period "
            f"{control_period:g} s, more than max_steps_per_episode = {cap:,} (memory grows "
            "with the episode length; raise max_steps_per_episode to allow it)"
        )
    return steps


@dataclass(frozen=True)
class TaskConfig:
    """Everything that defines the task; saved next to trained models.

    Attributes:
        scenario: a registered scenario name, a JSON path, a generator (``"random"`` or
            ``"random-envelope"``: a fresh seeded scenario every episode, docs/scenarios.md
            and docs/envelope.md) or a :class:`Scenario`; or a tuple of names/paths/
            scenarios, one per row (N of them: a fixed suite of different episodes in one
            batch, e.g. a validation suite).
        params: a parameter preset name or a :class:`DVSAParams`.
        nonidealities: ``"ideal"``, ``"realistic"``, ``"training"`` or a :class:`NonIdealities`.
        control_period: seconds per env step (the agent's decision period).
        substeps: simulation steps per env step (sim period = control_period / substeps).
        preview_times: reference preview horizons [s], multiples of control_period.
        random_duration: length of generated (``"random"``, ``"random-envelope"``) scenarios [s].
        max_steps_per_episode: cap on the control steps of one episode (memory grows with
            it); a longer scenario is refused with ValueError.

    Every field is checked on construction: ValueError or TypeError names the field, the value
    and what is allowed (ranges in docs/env.md, "Arguments").
    """

    scenario: str | Scenario | tuple[str | Scenario, ...] = "random"
    params: str | DVSAParams = "paper"
    nonidealities: str | NonIdealities = "realistic"
    control_period: float = 1e-4
    substeps: int = 1
    preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES
    random_duration: float = 2.0
    max_steps_per_episode: int = MAX_STEPS_PER_EPISODE

    def __post_init__(self) -> None:
        scenario = self.scenario
        entries = scenario if isinstance(scenario, tuple | list) else (scenario,)
        if isinstance(scenario, tuple | list) and not scenario:
            raise ValueError("scenario must not be an empty tuple (one scenario per row)")
        for entry in entries:
            if not isinstance(entry, str | Scenario | os.PathLike):
                raise TypeError(
                    "scenario must be a name, a JSON path, 'random' or a Scenario (or a tuple "
                    f"of them, one per row), got {type(entry).__name__}: {entry!r}"
                )
        if not isinstance(self.params, str | DVSAParams):
            raise TypeError(
                "params must be a preset name or a DVSAParams, got "
                f"{type(self.params).__name__}: {self.params!r}"
            )
        if not isinstance(self.nonidealities, str | NonIdealities):
            raise TypeError(
                "nonidealities must be a preset name or a NonIdealities, got "
                f"{type(self.nonidealities).__name__}: {self.nonidealities!r}"
            )
        dt = _number_in("control_period", self.control_period, *CONTROL_PERIOD_RANGE)
        _int_in("substeps", self.substeps, 1, MAX_SUBSTEPS)
        cap = _int_in("max_steps_per_episode", self.max_steps_per_episode, 1, MAX_STEPS_LIMIT)
        if not isinstance(self.preview_times, tuple | list):
            raise TypeError(
                f"preview_times must be a tuple of horizons [s], got {self.preview_times!r}"
            )
        for h in self.preview_times:
            _number_in("preview_times entry", h, dt, MAX_PREVIEW_TIME)
        duration = _number_in("random_duration", self.random_duration, dt, MAX_DURATION)
        episode_steps(duration, dt, cap, f"random_duration {duration:g} s")

    @classmethod
    def from_env_kwargs(
        cls, preview_times: tuple[float, ...] | None = None, **kwargs: object
    ) -> TaskConfig:
        """The config from an env constructor's keyword arguments (``preview_times=None``
        keeps the default horizons)."""
        if preview_times is not None:
            if not isinstance(preview_times, tuple | list | np.ndarray):
                raise TypeError(
                    f"preview_times must be a tuple of horizons [s], got {preview_times!r}"
                )
            kwargs["preview_times"] = tuple(preview_times)
        return cls(**kwargs)

    def resolved_params(self) -> DVSAParams:
        return preset(self.params) if isinstance(self.params, str) else self.params

    def resolved_nonidealities(self) -> NonIdealities:
        if isinstance(self.nonidealities, str):
            return nonidealities_preset(self.nonidealities)
        return self.nonidealities


class Task:
    """N torque-tracking episodes stepped together.

    Per step: apply the action (Eq. A1: u = a tau_max, a clipped to [-1, 1]), advance the
    simulator one control period with the scenario's disturbances and contact, compute the
    reward (Eq. R1), termination (|z_1| beyond the deflection limit, or a non-finite state) and
    truncation (end of the scenario).

    Args:
        config: the task.
        num_envs: N.
        plants: optionally the true parameters of every row where they differ from the
            config's (N entries; :class:`dvsa_gym.simulator.Simulator`'s ``plants``): the
            config's parameters stay what the task's limits and every model-based reader use.
    """

    def __init__(
        self, config: TaskConfig, num_envs: int, plants: Sequence[DVSAParams] | None = None
    ) -> None:
        if not isinstance(config, TaskConfig):
            raise TypeError(f"config must be a TaskConfig, got {type(config).__name__}")
        num_envs = _int_in("num_envs", num_envs, 1, MAX_NUM_ENVS)
        self.config = config
        self.params = config.resolved_params()
        self.nonidealities = config.resolved_nonidealities()
        check_randomization(self.params, self.nonidealities)
        self.num_envs = num_envs
        self.layout = ObservationLayout(tuple(config.preview_times))
        dt = config.control_period
        offsets = [0]
        for h in config.preview_times:
            k = round(h / dt)
            if k < 1 or not math.isclose(k * dt, h, rel_tol=1e-6):
                raise ValueError(
                    f"preview_times entry {h!r} s must be a positive multiple of "
                    f"control_period {dt!r} s"
                )
            offsets.append(k)
        self._preview_offsets = np.asarray(offsets, dtype=np.intp)
        self._fixed_scenarios: list[Scenario] | None = None
        """One scenario per row, or None for ``"random"`` (drawn at every reset)."""
        if isinstance(config.scenario, tuple | list):
            if len(config.scenario) != num_envs:
                raise ValueError(
                    f"scenario has {len(config.scenario)} entries (one per row), "
                    f"but num_envs is {num_envs}"
                )
            self._fixed_scenarios = [load_scenario(s) for s in config.scenario]
        elif isinstance(config.scenario, Scenario) or config.scenario not in GENERATORS:
            self._fixed_scenarios = [load_scenario(config.scenario)] * num_envs
        for scenario in self._fixed_scenarios or ():
            scenario.validate_levels(self.params.num_levels)
        for scenario in self._fixed_scenarios or ():
            episode_steps(
                scenario.duration, dt, config.max_steps_per_episode, f"scenario {scenario.name!r}"
            )
        self.sim = Simulator(
            self.params,
            self.nonidealities,
            dt,
            substeps=config.substeps,
            num_envs=num_envs,
            plants=plants,
        )
        self.batch = ScenarioBatch(self._fixed_scenarios or [_placeholder()] * num_envs)
        """The scenario of every row (for a generator, drawn anew at each reset)."""
        self._generator = (
            None
            if self._fixed_scenarios is not None
            else generator_arguments(config.scenario, self.params.num_levels,
                                     config.random_duration)
        )  # fmt: skip
        """The generator's arguments of :func:`kernels.restart_rows` (None: fixed scenarios)."""
        self.step_count = np.zeros(num_envs, dtype=np.int64)
        self.max_steps = np.ones(num_envs, dtype=np.int64)
        self.requested_level = np.zeros(num_envs, dtype=np.intp)
        # The scenario of every row sampled on the control grid, so that each step is a look-up:
        # (columns, N) arrays whose column c holds step window_start[i] + c of row i. All rows
        # share the current column (a partial reset starts the new episodes mid-window), so one
        # step reads one contiguous (N,) slice of each array; the window is refilled before the
        # next step would read past its end. Steps read the schedules at their column and the
        # next, so those need WINDOW_STEPS columns; the reference needs the preview beyond.
        # Columns are sampled only up to a frontier F, the same for every row: the schedules
        # hold columns [0, F) and the reference [0, F + preview); F moves FILL_CHUNK columns
        # on when the next step would reach it, and the window restarts at its end.
        self._preview_columns = int(self._preview_offsets[-1])
        self._window_size = WINDOW_STEPS + self._preview_columns
        self._frontier = 0
        # columns per chunk, at most the window; a step reads its column and the next, so >= 2
        self._chunk = max(2, min(WINDOW_STEPS, max(FILL_CHUNK, FILL_ELEMENTS // num_envs)))
        self._window_start = np.zeros(num_envs, dtype=np.int64)
        # np.full, not np.zeros: written now, so the pages are mapped here and not by the first
        # pass of the frontier through the window (page faults inside the steps)
        self._window = np.full((self._window_size, num_envs), 0.0)
        shape = (WINDOW_STEPS, num_envs)
        self._window_motor_disturbance = np.full(shape, 0.0)
        self._window_load_disturbance = np.full(shape, 0.0)
        self._window_level = np.full(shape, 0, dtype=np.intp)
        self._window_contact = np.full(shape, False)
        self._windows = (
            self._window,
            self._window_motor_disturbance,
            self._window_load_disturbance,
            self._window_level,
            self._window_contact,
        )
        self._has_contact_events = True
        self._rows = np.arange(num_envs)
        self._none_frozen = np.zeros(num_envs, dtype=bool)
        """The kernels' ``frozen`` argument when every row steps."""
        self._offsets = self._preview_offsets[None, :]
        self._reference_columns = np.asarray(self.layout.reference_columns(), dtype=np.intp)
        self._entry_columns = np.asarray(self.layout.entry_columns(), dtype=np.intp)
        self._reward_weights = (
            TORQUE_ERROR_SCALE,
            EFFORT_WEIGHT,
            REFUSAL_WEIGHT,
            WORST_STEP_REWARD,
        )
        parallel = kernels.threaded(num_envs)
        self._parallel = parallel
        self._step_kernel = kernels.step_episodes_parallel if parallel else kernels.step_episodes
        self._observe_kernel = (
            kernels.observe_episodes_parallel if parallel else kernels.observe_episodes
        )
        self._step_observe_kernel = (
            kernels.step_observe_episodes_parallel if parallel else kernels.step_observe_episodes
        )
        """The compiled step, observation and fused kernels: on numba's threads for a batch
        that ``kernels.threaded`` (the same numbers)."""
        self._deflection_limit = float(self.params.deflection_limit)
        self._joint_torque_limit = float(self.params.joint_torque_limit)

    def _tiles(self) -> tuple[int, ...]:
        """The extra argument of the parallel kernels (their row tiles), none for the serial."""
        return (kernels.parallel_tiles(self.num_envs),) if self._parallel else ()

    def _episodes(self) -> tuple:
        """The per-row episode arrays in the order of :mod:`dvsa_gym.kernels`."""
        return (self.step_count, self.max_steps, self._window_start, self.requested_level)

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        rngs: Sequence[np.random.Generator],
        mask: np.ndarray | None = None,
        start_column: int | None = None,
    ) -> None:
        """Start new episodes in the rows selected by ``mask`` (all if None); row i draws its
        scenario, parameters and noise from ``rngs[i]`` only. Unless every row starts over, the
        new episodes start at window column ``start_column`` of the shared grid (default: the
        current step's; :meth:`step_observe` passes the next step's)."""
        n = self.num_envs
        mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        rows = np.flatnonzero(mask)
        if rows.size == 0:
            return
        # before the step counts of ``rows`` go back to 0
        column = self._column() if start_column is None else start_column
        if self._restarts_compiled(rngs, rows):
            self._restart(rngs, rows, column)
            return
        if self._fixed_scenarios is None:  # a generator: one table row per reset row
            name = self.config.scenario
            duration = self.config.random_duration
            table = draw_tables(name, rngs, self.params.num_levels, duration, rows=rows)
            self.batch.set_table(rows, table, GENERATED_CAPS, name, DESCRIPTIONS[name])
        batch = self.batch
        initial_level = batch.initial_level  # (N,) int64: read by the simulator at ``rows``
        self.sim.reset(rngs, initial_level, batch.initial_contact, mask)
        self._has_contact_events = batch.has_contact_events
        # every row at step 0 restarts the window grid; else the new episodes start at the
        # current column of the shared grid
        first = 0 if rows.size == n else column
        kernels.start_episode_rows(rows, first, batch.duration, initial_level,
                                   self.config.control_period, self._episodes())  # fmt: skip
        if rows.size == n or self._frontier == 0:  # a new grid, or no row has started yet
            self._frontier = self._chunk
        self._fill_window(rows, first)

    def _restarts_compiled(self, rngs: Sequence[np.random.Generator], rows: np.ndarray) -> bool:
        """Whether a reset of ``rows`` is :meth:`_restart`'s one compiled call: some rows, not
        all, start over mid-window in a task whose scenarios are generated and whose plants
        are not randomized, with PCG64 :class:`RowGenerators` (the autoresets of a vector env)."""
        return (
            self._generator is not None
            and 0 < rows.size < self.num_envs
            and self._frontier > 0
            and isinstance(rngs, RowGenerators)
            and rngs.compiled
            and not self.nonidealities.randomizes
            and self.batch._caps == GENERATED_CAPS
        )

    def _restart(self, rngs: RowGenerators, rows: np.ndarray, column: int) -> None:
        """:meth:`reset` of ``rows`` at window column ``column`` when
        :meth:`_restarts_compiled`: the scenario draws, the batch's arrays, the joints, the
        episode counters and the window columns in one call (:func:`kernels.restart_rows`,
        the same numbers)."""
        sim, batch = self.sim, self.batch
        grid = (self.config.control_period, self._frontier, self._preview_columns)
        kernels.restart_rows(rows, column, rngs.states_of(rows), self._generator,
                             batch._writer_arrays(), sim._joints(), sim._noise_left,
                             self._episodes(), self._windows, grid)  # fmt: skip
        name = self.config.scenario
        batch._named(rows, name, DESCRIPTIONS[name])
        batch._update_flags()
        sim._noise_due = sim._noisy
        self._has_contact_events = batch.has_contact_events

    def _column(self) -> int:
        """The window column of the current step, the same for every row."""
        return int(self.step_count[0] - self._window_start[0])

    def _fill_window(
        self, rows: np.ndarray, first_column: int, first_reference: int | None = None
    ) -> None:
        """Sample the scenario of ``rows`` on the control grid into the window columns
        ``first_column`` up to the frontier (column c of row i is its step
        ``window_start[i] + c``): disturbances, stiffness request and contact, and the
        reference from ``first_reference`` (default ``first_column``) up to the preview beyond
        the frontier, so that each step is a look-up."""
        if rows.size == 0:
            return
        first_reference = first_column if first_reference is None else first_reference
        stop, start, dt = self._frontier, self._window_start, self.config.control_period
        # each written into its window in one compiled pass
        self.batch.reference_into(
            rows, first_reference, start, dt, self._window, stop + self._preview_columns
        )
        self.batch.schedules_into(rows, first_column, start, dt, self._windows[1:], stop)

    def _advance_frontier(self) -> None:
        """Called when the next step would read at or past the frontier: sample the next
        chunk of columns of every row (the reference already holds the preview beyond the old
        frontier), or, at the end of the window, start a new one at the current step of every
        row."""
        frontier = self._frontier
        if frontier < WINDOW_STEPS:
            self._frontier = min(frontier + self._chunk, WINDOW_STEPS)
            self._fill_window(self._rows, frontier, frontier + self._preview_columns)
            return
        self._window_start[:] = self.step_count
        self._frontier = self._chunk
        self._fill_window(self._rows, 0)

    def torque_reference(self) -> np.ndarray:
        """(N, 1 + P) reference now and at the preview horizons [Nm]."""
        columns = (self.step_count - self._window_start)[:, None] + self._offsets
        return self._window[columns, self._rows[:, None]]

    # ------------------------------------------------------------------ step
    def step(
        self, motor_action: np.ndarray, level_request: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one control period; returns (reward, terminated, truncated), each (N,).

        ``motor_action`` (N,) is the normalized command a in [-1, 1] (clipped, Eq. A1),
        ``level_request`` (N,) the stiffness level sent to the mechanism. The work is done by
        :func:`dvsa_gym.kernels.step_episodes` (Eqs. A1, R1, R2 and the physics).
        """
        n = self.num_envs
        level_request = per_row(level_request, n, np.intp)
        reward = np.empty(n)
        terminated = np.empty(n, dtype=bool)
        truncated = np.empty(n, dtype=bool)
        sim = self.sim
        column = self._column()
        try:
            self._step_kernel(
                per_row(motor_action, n, np.float64),
                level_request,
                column,
                self._episodes(),
                self._windows,
                self._has_contact_events,
                self._deflection_limit,
                self._joint_torque_limit,
                self._reward_weights,
                reward,
                terminated,
                truncated,
                self._none_frozen,
                sim._joints(),
                sim._tables(),
                sim._constants,
                *self._tiles(),
            )
        except ValueError:
            raise ValueError(
                f"level_request must be in [0, {self.params.num_levels - 1}], got {level_request}"
            ) from None
        if column + 2 >= self._frontier:  # the next step reads columns column + 1, + 2
            self._advance_frontier()
        return reward, terminated, truncated

    def step_observe(
        self,
        motor_action: np.ndarray,
        level_request: np.ndarray,
        rngs: Sequence[np.random.Generator],
        out: np.ndarray,
        truth: np.ndarray,
        restart: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`step`, then :meth:`observation` into ``out`` and :meth:`truth` into ``truth``
        (6, N): the same numbers, in one compiled call
        (:func:`dvsa_gym.kernels.step_observe_episodes`) unless the scenario windows' frontier
        is reached in between (then the three calls). The sensor noise this reading needs is
        drawn before the physics: the physics draws nothing, so every row's Generator gives the
        same numbers in the same order. ``motor_action`` (N,) float64 and ``level_request``
        (N,) intp must be C-contiguous (what :func:`dvsa_gym.env.validate_action` returns).

        ``restart`` (N,) bool: Gymnasium's next-step autoreset in the same call. Those rows
        start new episodes (:meth:`reset`), sit the step out (reward 0, neither terminated nor
        truncated) and return their first observation: the numbers of :meth:`step`, then
        :meth:`reset` of those rows, then :meth:`observation`. In the compiled call they are
        reset first, at the next step's column, and the kernel leaves them where they are.
        """
        sim = self.sim
        column = self._column()
        restarting = restart is not None and restart.any()
        if column + 2 >= self._frontier or (restarting and restart.all()):
            reward, terminated, truncated = self.step(motor_action, level_request)
            if restarting:
                self.reset(rngs, restart)
                reward[restart], terminated[restart], truncated[restart] = 0.0, False, False
            self.observation(rngs, out)
            truth[...] = self.truth()
            return reward, terminated, truncated
        if restarting:
            self.reset(rngs, restart, start_column=column + 1)
        if sim._noise_due:
            sim._refill_noise(rngs)
        n = self.num_envs
        reward = np.empty(n)
        terminated = np.empty(n, dtype=bool)
        truncated = np.empty(n, dtype=bool)
        try:
            exhausted = self._step_observe_kernel(
                motor_action,
                level_request,
                column,
                self._episodes(),
                self._windows,
                self._has_contact_events,
                self._deflection_limit,
                self._joint_torque_limit,
                self._reward_weights,
                reward,
                terminated,
                truncated,
                restart if restarting else self._none_frozen,
                out,
                self._preview_offsets,
                self._reference_columns,
                self._entry_columns,
                truth,
                sim._joints(),
                sim._noise(),
                sim._tables(),
                sim._constants,
                *self._tiles(),
            )
        except ValueError:
            raise ValueError(
                f"level_request must be in [0, {self.params.num_levels - 1}], got {level_request}"
            ) from None
        sim._count_reading(exhausted)
        return reward, terminated, truncated

    # ------------------------------------------------------------------ outputs
    def observation(
        self, rngs: Sequence[np.random.Generator], out: np.ndarray | None = None
    ) -> np.ndarray:
        """(N, size) observation: sensor readings (Eq. M10), reference with preview, levels.

        ``out``, if given, is a C-contiguous (N, size) float64 or float32 array to fill (the
        envs fill a fresh float32 array); row i draws its sensor noise from ``rngs[i]``.
        """
        n, size = self.num_envs, self.layout.size
        if out is None:
            out = np.empty((n, size))
        elif out.shape != (n, size):
            raise ValueError(f"out must have shape {(n, size)}, got {out.shape}")
        sim = self.sim
        sim._refill_noise(rngs)
        exhausted = self._observe_kernel(
            out,
            self._column(),
            self.requested_level,
            self._window,
            self._preview_offsets,
            self._reference_columns,
            self._entry_columns,
            sim._joints(),
            sim._noise(),
            sim._tables(),
            sim._constants,
            *self._tiles(),
        )
        sim._count_reading(exhausted)
        return out

    def truth(self) -> np.ndarray:
        """(6, N) physical truth in SI units, rows in :data:`TRUTH_KEYS` order: true torque
        [Nm], deflection [rad], true stiffness [Nm/rad], time [s], torque reference [Nm] and
        applied motor torque [Nm]; computed afresh on each call."""
        out = np.empty((len(TRUTH_KEYS), self.num_envs))
        sim = self.sim
        kernels.episode_truth(
            out, self._column(), self._window, sim._joints(), sim._tables(), sim._constants
        )
        return out

    def info(self, truth: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Physical truth in SI units, arrays of shape (N,) (keys documented in docs/env.md),
        from ``truth`` (what :meth:`truth` returns now; computed if None)."""
        truth = self.truth() if truth is None else truth
        torque, deflection, stiffness, time_s, torque_ref, motor_torque = truth
        return {
            "time_s": time_s,
            "torque": torque,
            "torque_ref": torque_ref,
            "motor_torque": motor_torque,
            "deflection": deflection,
            "stiffness_level": self.sim.level.copy(),
            "stiffness": stiffness,
            "switch_blocked": self.sim.switch_blocked.copy(),
        }

    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        """The scenario of every row (built on demand for generated rows)."""
        return self.batch.scenarios

    def scenario_of(self, row: int) -> Scenario:
        """The scenario of one row (built on demand for a generated row)."""
        return self.batch.scenario_of(row)


def _placeholder() -> Scenario:
    """A trivial scenario used before the first reset of a ``"random"`` task."""
    from dvsa_gym.scenarios import ReferenceSegment

    return Scenario(
        name="unset", duration=1.0, reference=(ReferenceSegment(kind="step", t=0.0, value=0.0),)
    )
