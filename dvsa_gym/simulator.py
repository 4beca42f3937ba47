"""Batched DVSA simulator: the two-mass dynamics, the stiffness-switch mechanism and the
non-idealities, stepped for N joints at once. No Gymnasium here: the single env, the vector env
and controllers on the bare model all use this class.

Order of operations in one control period (docs/model.md, "Simulation kernels"):

1. the stiffness request is accepted (starts a 0.1 s switch) only when the joint is idle at
   another level and |z_1| < ``switch_deflection_threshold``; otherwise it is refused and
   reported in ``switch_blocked``; requests during a switch are ignored until it ends;
2. the motor command passes the one-period actuation delay (if on);
3. ``substeps`` inner ZOH steps (Eq. M4) with the motor torque limited to the torque-speed
   envelope (Eq. M8, if on) and Coulomb friction (Eq. M9, if on) re-evaluated each inner step;
4. the sensors are read (Eq. M10): deflection with noise and quantization, torque computed from
   it with the *nominal* stiffness (the controller cannot know the true K), velocities with noise.

The per-row work runs in the compiled kernels of :mod:`dvsa_gym.kernels`; this class owns the
arrays, builds the ZOH tables (:mod:`dvsa_gym.dynamics`), draws the noise blocks and the
randomized parameters from each row's Generator, and answers queries.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dvsa_gym import dynamics, kernels
from dvsa_gym.dynamics import TH_M, W_L
from dvsa_gym.generators import RowGenerators, draw_standard_normal
from dvsa_gym.params import DVSAParams, NonIdealities, randomized

ROW_PLANT_FIELDS = (
    "motor_inertia",
    "load_inertia",
    "motor_damping",
    "load_damping",
    "level_stiffness_scale",
)
"""The :class:`DVSAParams` fields in which one row's true plant may differ from another's in one
:class:`Simulator`: they enter only the row's ZOH table and true stiffness (Eq. M4), the fields
that parameter randomization draws per row (:func:`dvsa_gym.params.randomized`)."""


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
    """N DVSA joints stepped together by one compiled call per step (:mod:`dvsa_gym.kernels`).

    The arrays below (``state``, ``level``, ``target``, ...) are updated in place by
    :meth:`step`; copy them to keep a snapshot.

    Args:
        params: nominal parameters (what a model-based controller is told).
        nonidealities: switchable hardware effects.
        control_period: seconds between commands (one ``step``).
        substeps: inner ZOH steps per control period (the simulation period is
            ``control_period / substeps``).
        num_envs: N, the leading axis of every array.
        plants: optionally the true parameters of every row (N entries, kept across resets),
            where they differ from ``params``: a model-mismatch case beside nominal ones in one
            batch. A plant may differ from ``params`` only in :data:`ROW_PLANT_FIELDS`, the
            fields that enter a row's ZOH table alone (those that parameter randomization
            draws per row); its table is ``dynamics.discretize(plant)``'s, as a simulator made
            with ``params=plant`` has. Not with ``param_randomization`` > 0, which draws the
            rows' plants itself.
    """

    NOISE_BLOCK = 256
    """Sensor-noise periods drawn per Generator call (one (256, 3) block per row)."""

    def __init__(
        self,
        params: DVSAParams,
        nonidealities: NonIdealities,
        control_period: float,
        substeps: int = 1,
        num_envs: int = 1,
        plants: Sequence[DVSAParams] | None = None,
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
        ni = nonidealities
        self._nominal = dynamics.discretize(params, self.sim_period)
        self.nominal_stage_stiffness = self._nominal.stiffness
        """(stages,) nominal K of every stage [Nm/rad] (read-only)."""
        self.true_params: list[DVSAParams] = [params] * n
        # Kernel tables (writable copies, so that numba compiles one signature): [A_d | B_d] and
        # K of every (contact, stage) mode, one table shared by all rows until parameters are
        # randomized, then one per row (``_table_row`` maps rows to tables).
        self._G = np.concatenate([self._nominal.A_d, self._nominal.B_d], axis=-1)[None]
        self._K = np.array(self._nominal.stiffness)[None]
        self._nominal_K = np.array(self._nominal.stiffness)
        self._table_row = np.zeros(n, dtype=np.intp)
        if plants is not None:
            self._use_plants(plants)
        # Scalars of the kernels, in the order documented in dvsa_gym.kernels.
        self._constants = (
            float(params.gear_ratio),
            float(params.switch_deflection_threshold),
            float(params.switch_duration),
            int(params.num_levels),
            int(params.switch_stages),
            bool(ni.actuation_delay),
            bool(ni.motor_saturation),
            float(params.motor_torque_limit),
            float(params.motor_no_load_speed),
            float(ni.coulomb_friction),
            float(ni.friction_smoothing_speed),
            int(substeps),
            float(self.sim_period),
            float(self.control_period),
            float(ni.deflection_noise_std),
            float(ni.velocity_noise_std),
            float(ni.deflection_resolution),
        )
        # Sensor noise: row i draws a block of NOISE_BLOCK x 3 standard normals from its own
        # Generator when its last block is used up (and after a reset), and uses one entry per
        # reading, last entry first. The entry of reading number m (all rows are read together)
        # is kept in slot m % NOISE_BLOCK of the ring, so that a reading of all rows takes one
        # contiguous slice whatever the phase of each row's block.
        self._noisy = ni.deflection_noise_std > 0.0 or ni.velocity_noise_std > 0.0
        self._noise_ring = np.zeros((self.NOISE_BLOCK, n, 3))
        self._noise_left = np.zeros(n, dtype=np.intp)
        self._readings = 0
        self._noise_due = self._noisy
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

    def _use_plants(self, plants: Sequence[DVSAParams]) -> None:
        """One ZOH table per distinct plant of ``plants`` (the ``plants`` argument)."""
        plants = list(plants)
        n = self.num_envs
        if len(plants) != n:
            raise ValueError(f"plants has {len(plants)} entries, but num_envs is {n}")
        if self.nonidealities.randomizes:
            raise ValueError(
                "plants cannot be given with param_randomization > 0 (it draws every row's "
                f"plant), got param_randomization={self.nonidealities.param_randomization!r}"
            )
        fixed = {
            f.name: getattr(self.params, f.name)
            for f in dataclasses.fields(self.params)
            if f.name not in ROW_PLANT_FIELDS
        }
        tables: dict[DVSAParams, int] = {self.params: 0}
        for i, plant in enumerate(plants):
            if not isinstance(plant, DVSAParams):
                raise TypeError(f"plants[{i}] must be a DVSAParams, got {type(plant).__name__}")
            for name, value in fixed.items():
                if getattr(plant, name) != value:
                    raise ValueError(
                        f"plants[{i}].{name} is {getattr(plant, name)!r} but params has "
                        f"{value!r}; a row's plant may differ only in {ROW_PLANT_FIELDS}"
                    )
            tables.setdefault(plant, len(tables))
        G, K = [self._G[0]], [self._K[0]]
        for plant in list(tables)[1:]:
            model = dynamics.discretize(plant, self.sim_period)
            G.append(np.concatenate([model.A_d, model.B_d], axis=-1))
            K.append(np.array(model.stiffness))
        self._G, self._K = np.stack(G), np.stack(K)
        self._table_row = np.array([tables[p] for p in plants], dtype=np.intp)
        self.true_params = plants

    # ------------------------------------------------------------------ kernel arguments
    def _joints(self) -> tuple:
        """The per-row arrays in the order of :mod:`dvsa_gym.kernels` (built on each call, so
        that a replaced attribute is seen)."""
        return (
            self.state,
            self.level,
            self.target,
            self.switch_elapsed,
            self.contact,
            self.contact_angle,
            self.pending_command,
            self.motor_torque,
            self.switch_blocked,
            self.time,
        )

    def _tables(self) -> tuple:
        return (self._G, self._table_row, self._K, self._nominal_K)

    def _noise(self) -> tuple:
        return (self._noise_ring, self._noise_left, self._readings % self.NOISE_BLOCK)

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
        rows = np.arange(n) if mask is None else np.flatnonzero(np.asarray(mask, dtype=bool))
        # a few rows of a partial reset: index, not mask, and read only those rows
        level = _at_rows(initial_level, n, rows, np.intp)
        if level.size and (level.min() < 0 or level.max() >= self.params.num_levels):
            raise ValueError(
                f"initial_level must be in [0, {self.params.num_levels - 1}], got {level}"
            )
        contact = _at_rows(initial_contact, n, rows, bool)
        kernels.reset_joint_rows(rows, level, contact, self._joints(), self._noise_left)
        self._noise_due = self._noisy
        if self.nonidealities.randomizes:
            self._randomize(rngs, rows, self.nonidealities.param_randomization)

    def _randomize(
        self, rngs: Sequence[np.random.Generator], rows: np.ndarray, fraction: float
    ) -> None:
        if rows.size == 0:
            return
        if self._G.shape[0] == 1:  # switch from the shared table to one table per joint
            n = self.num_envs
            self._G = np.repeat(self._G, n, axis=0)
            self._K = np.repeat(self._K, n, axis=0)
            self._table_row = np.arange(n, dtype=np.intp)
        f_K = self.nonidealities.stiffness_fraction
        drawn = [randomized(self.params, fraction, rngs[i], f_K) for i in rows]
        K = dynamics.stage_stiffness_rows(
            np.array([p.level_stiffness for p in drawn]), self.params.switch_stages
        )
        # All (contact, stage) modes of the rows in batched exact ZOHs (no BLAS threads), in
        # chunks of RANDOMIZE_CHUNK rows so that A and B stay in cache; written in place when
        # every row is drawn.
        in_place = rows.size == self.num_envs and self._G.flags.c_contiguous
        for first in range(0, rows.size, RANDOMIZE_CHUNK):
            chunk = slice(first, first + RANDOMIZE_CHUNK)
            A, B = dynamics.plant_matrices(drawn[chunk], K[chunk])
            A = A.reshape(A.shape[0], -1, 4, 4)
            B = B.reshape(B.shape[0], -1, 4, 3)
            if in_place:
                out = self._G[chunk].reshape(A.shape[:2] + (4, 7))
                dynamics.zoh_modes(A, B, self.sim_period, out=out)
            else:
                modes = dynamics.zoh_modes(A, B, self.sim_period)
                self._G[rows[chunk]] = modes.reshape((A.shape[0],) + self._G.shape[1:])
        self._K[rows] = K
        for i, p in zip(rows, drawn, strict=True):
            self.true_params[i] = p

    # ------------------------------------------------------------------ queries
    def _stage(self) -> np.ndarray:
        """(N,) row of the stage tables of each joint now (its level, or its switch stage)."""
        return kernels.current_stages(self._joints(), self._constants)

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
        return bool(self.switch_blocked.any())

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
        """Advance one control period (:func:`dvsa_gym.kernels.advance_joints`).

        Args:
            motor_command: commanded motor torque u [Nm] (motor side), shape (N,).
            level_request: requested stiffness level, ints in [0, num_levels), shape (N,).
            motor_disturbance: d_m [Nm] on the motor side, held over the period.
            load_disturbance: d_l [Nm] on the load side, held over the period.
            contact: environment contact on/off; None keeps the current state. At contact
                onset the environment's rest angle th_c is the load angle at that instant.
        """
        n = self.num_envs
        level_request = per_row(level_request, n, np.intp)
        contact_request = self.contact if contact is None else per_row(contact, n, np.bool_)
        try:
            kernels.advance_joints(
                per_row(motor_command, n, np.float64),
                level_request,
                per_row(motor_disturbance, n, np.float64).reshape(1, n),
                per_row(load_disturbance, n, np.float64).reshape(1, n),
                contact_request.reshape(1, n),
                contact is not None,
                0,
                self._joints(),
                self._tables(),
                self._constants,
            )
        except ValueError:
            raise ValueError(
                f"level_request must be in [0, {self.params.num_levels - 1}], got {level_request}"
            ) from None

    # ------------------------------------------------------------------ sensors
    def _refill_noise(self, rngs: Sequence[np.random.Generator]) -> None:
        """Before a reading: draw a fresh block of NOISE_BLOCK x 3 standard normals for every
        row that used up its block, row i from ``rngs[i]``, into the ring: straight in, all rows
        in one compiled call, for :class:`~dvsa_gym.generators.RowGenerators`
        (:meth:`~dvsa_gym.generators.RowGenerators.standard_normal_ring`), else one Generator
        call per block (:func:`dvsa_gym.generators.draw_standard_normal`) put in place by
        :func:`dvsa_gym.kernels.place_noise`."""
        if not self._noise_due:
            return
        rows = np.flatnonzero(self._noise_left == 0)
        slot = self._readings % self.NOISE_BLOCK
        if isinstance(rngs, RowGenerators) and rngs.compiled:  # straight into the ring
            # a threaded batch refills ~N / 256 rows a step, each 768 draws: threads pay
            threaded = kernels.threaded(self.num_envs)
            rngs.standard_normal_ring(rows, self._noise_ring, slot, threaded)
        else:
            blocks = np.empty((rows.size, self.NOISE_BLOCK, 3))
            draw_standard_normal(rngs, rows, blocks)
            kernels.place_noise(self._noise_ring, blocks, rows, slot)
        self._noise_left[rows] = self.NOISE_BLOCK
        self._noise_due = False

    def _count_reading(self, exhausted: int) -> None:
        """After a reading of all rows: ``exhausted`` rows used up their noise block."""
        if self._noisy:
            self._readings += 1
            self._noise_due = exhausted > 0

    def measure(self, rngs: Sequence[np.random.Generator]) -> Measurement:
        """Read the sensors (Eq. M10, :func:`dvsa_gym.kernels.measure_joints`); row i draws its
        noise from ``rngs[i]``."""
        self._refill_noise(rngs)
        out = np.empty((self.num_envs, 5))
        exhausted = kernels.measure_joints(
            out,
            _MEASUREMENT_COLUMNS,
            self._joints(),
            self._noise(),
            self._tables(),
            self._constants,
        )
        self._count_reading(exhausted)
        out = out.T.copy()  # one contiguous (N,) array per reading
        return Measurement(
            torque=out[0],
            deflection=out[1],
            deflection_rate=out[2],
            motor_velocity=out[3],
            load_velocity=out[4],
        )


RANDOMIZE_CHUNK = 32
"""Rows whose randomized plants are discretized together (their A and B, 2 MiB, stay in cache)."""
_MEASUREMENT_COLUMNS = np.arange(5)
"""Columns of :meth:`Simulator.measure`'s (N, 5) buffer, in :class:`Measurement`'s order."""


def _at_rows(value: np.ndarray | float, n: int, rows: np.ndarray, dtype: type) -> np.ndarray:
    """``value`` (a scalar or (n,)) at ``rows``, as ``dtype``: only those rows are read."""
    if isinstance(value, np.ndarray) and value.shape == (n,):
        return value[rows].astype(dtype, copy=False)
    return np.broadcast_to(np.asarray(value, dtype=dtype), (n,))[rows]


def per_row(value: np.ndarray | float, n: int, dtype: type) -> np.ndarray:
    """``value`` as a C-contiguous (n,) array of ``dtype`` (a scalar is broadcast), the one
    signature the kernels are compiled for."""
    array = np.asarray(value, dtype=dtype)
    if array.shape != (n,):
        if array.size != n and array.size != 1:
            raise ValueError(f"expected {n} value(s) (one per row), got shape {array.shape}")
        array = np.broadcast_to(array.reshape(-1) if array.size == n else array.reshape(()), (n,))
    return np.ascontiguousarray(array)


__all__ = ["Measurement", "Simulator", "TH_M", "W_L"]
