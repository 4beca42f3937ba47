"""Scenarios evaluated for N environments at once: :class:`ScenarioBatch` compiles each row's
reference to pieces of Eq. (S5) and samples references, requests, contact and disturbances."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dvsa_gym.scenarios import kernels as scenario_kernels
from dvsa_gym.scenarios import tables
from dvsa_gym.scenarios.schema import Scenario

_NUM_COEFFICIENTS = 6
"""(a_0, a_1, A, b_0, b_1, b_2) of Eq. (S5)."""


class ScenarioBatch:
    """N scenarios, one per environment, compiled to padded NumPy arrays and evaluated together.

    The reference of every row is compiled to pieces of Eq. (S5)
    (:func:`dvsa_gym.scenarios.kernels.write_rows`). A query at times t (N, k) first finds, per
    row, the piece at its earliest time and how many piece starts its times straddle. Rows that
    straddle none (most of them, for a short chunk of time) take their six coefficients as one
    per-row constant; the others count piece starts <= t element-wise (one comparison per
    straddled start) and gather the coefficients. The slope and wave terms are computed only for
    the rows that have them, so a batch of steps costs a copy. The per-step schedules (stiffness
    requests, contact events, disturbances) loop over their few columns with (N,) operations and
    return at once when no row has any. Rows are replaced with :meth:`set` (partial reset of a
    vector env) or, from a scenario table (:mod:`dvsa_gym.scenarios.tables`), with
    :meth:`set_table`.

    Args:
        scenarios: one scenario per row, N >= 1.
    """

    def __init__(self, scenarios: Sequence[Scenario]) -> None:
        scenarios = list(scenarios)
        if not scenarios:
            raise ValueError("ScenarioBatch needs at least one scenario, got 0")
        n = len(scenarios)
        self.num_envs = n
        """N, the number of rows."""
        self.duration = np.zeros(n)
        """Episode length of each row [s], (N,)."""
        self.initial_level = np.zeros(n, dtype=np.int64)
        """Stiffness level at reset of each row, (N,)."""
        self.initial_contact = np.zeros(n, dtype=bool)
        """Contact state at reset of each row, (N,)."""
        self._rows = np.arange(n)
        self._scenarios: list[Scenario | None] = [None] * n
        """Each row's Scenario object; None where the row was set from a table and no one has
        asked for the object yet (:attr:`scenarios` builds it from ``_names`` and the table)."""
        self._names: list[tuple[str, str]] = [("", "")] * n
        self._caps = (0, 0, 0, 0)
        self._table = np.zeros((n, tables.layout(self._caps)[-1]))
        self._allocate(self._caps)
        self.set(self._rows, scenarios)

    # ------------------------------------------------------------------ storage
    def _allocate(self, caps: tuple[int, int, int, int]) -> None:
        """(Re)allocate the padded arrays for table capacities ``caps`` (segments, requests,
        contact events, disturbances) and move the stored table to them; the caller then writes
        every row."""
        n = self.num_envs
        segments, requests, events, disturbances = caps
        pieces = 2 * segments  # a ramp or chirp may add a constant tail piece
        self._table = _widen(self._table, self._caps, caps)
        self._caps = caps
        # Piece starts (P + 1, N), padded with inf; the extra inf row is "no next start".
        self._piece_start = np.full((pieces + 1, n), math.inf)
        # Coefficients (6, N, P + 1) of Eq. (S5); column 0 is the zero reference before the
        # first piece, so the piece index is the number of starts <= t.
        self._coefficients = np.zeros((_NUM_COEFFICIENTS, n, pieces + 1))
        self._flat = [self._coefficients[i].reshape(-1) for i in range(_NUM_COEFFICIENTS)]
        """Flat views of the coefficients, (N (P + 1),) each."""
        self._row_base = self._rows * (pieces + 1)
        # Per-step schedules are stored column-major, (width, N), for contiguous (N,) columns.
        self._request_t = np.full((requests, n), math.inf)
        self._request_level = np.zeros((requests, n), dtype=np.int64)
        self._event_t = np.full((events, n), math.inf)
        self._event_on = np.zeros((events, n), dtype=bool)
        # Disturbances per side as A sin(omega t + phase) on [start, end); a step has omega = 0
        # and phase = pi/2 (sin = 1 exactly). Padding: start = end = 0, never active.
        self._disturbance = {
            side: {
                name: np.zeros((disturbances, n))
                for name in ("start", "end", "amplitude", "omega", "phase")
            }
            for side in ("motor", "load")
        }
        names = ("start", "end", "amplitude", "omega", "phase")
        self._disturbance_sides = tuple(
            tuple(self._disturbance[side][k] for k in names) for side in ("motor", "load")
        )
        """(motor, load), each (start, end, amplitude, omega, phase): the kernels' order."""
        # The most requests and events of any row, and which disturbance columns (per side)
        # some row has used and which held a sine, updated by every write (a column stays
        # flagged once used: an unused flagged column only costs time, it adds exact zeros).
        self._flags = (
            np.zeros(2, dtype=np.int64),
            np.zeros((2, disturbances), dtype=bool),
            np.zeros((2, disturbances), dtype=bool),
        )

    def set(self, rows: np.ndarray | Sequence[int], scenarios: Sequence[Scenario]) -> None:
        """Replace the scenarios of ``rows`` (int indices, or a boolean mask of length N).

        Reallocates (and rewrites every row) when a new scenario needs wider arrays.
        """
        rows = self._row_indices(rows)
        scenarios = list(scenarios)
        if len(rows) != len(scenarios):
            raise ValueError(
                f"set() needs one scenario per row, got {len(rows)} rows and "
                f"{len(scenarios)} scenarios"
            )
        for scenario in scenarios:
            if not isinstance(scenario, Scenario):
                raise TypeError(f"ScenarioBatch holds Scenario objects, got {scenario!r}")
        caps = tuple(
            max(a, b) for a, b in zip(tables.capacities(scenarios), self._caps, strict=True)
        )
        self._write(rows, tables.table_of(scenarios, caps), caps)
        for row, scenario in zip(rows.tolist(), scenarios, strict=True):
            self._scenarios[row] = scenario

    def set_table(
        self,
        rows: np.ndarray,
        table: np.ndarray,
        caps: tuple[int, int, int, int],
        name: str,
        description: str = "",
    ) -> None:
        """Replace the scenarios of ``rows`` by the rows of a scenario table
        (:mod:`dvsa_gym.scenarios.tables`, capacities ``caps``), all named ``name``: the fast
        path of a generator's reset. The :class:`Scenario` objects are built only when asked
        for (:attr:`scenarios`)."""
        rows = self._row_indices(rows)
        if table.shape != (rows.size, tables.layout(caps)[-1]):
            raise ValueError(f"table must have shape ({rows.size}, width of {caps}), got "
                             f"{table.shape}")  # fmt: skip
        self._write(rows, table, caps)
        self._named(rows, name, description)

    def _named(self, rows: np.ndarray, name: str, description: str) -> None:
        """Name the generated table rows just written for ``rows`` (their :class:`Scenario`
        objects are built when asked for)."""
        names = (name, description)
        for row in rows.tolist():
            self._scenarios[row] = None
            self._names[row] = names

    def _writer_arrays(self) -> tuple:
        """The stored table and the arrays :func:`dvsa_gym.scenarios.kernels.write_rows`
        writes, in the order of :func:`dvsa_gym.kernels.restart_rows`'s ``batch``: (table,
        caps, header, piece starts, coefficients, requests, events, sides, flags)."""
        return (
            self._table,
            self._caps,
            (self.duration, self.initial_level, self.initial_contact),
            self._piece_start,
            self._coefficients,
            (self._request_t, self._request_level),
            (self._event_t, self._event_on),
            self._disturbance_sides,
            self._flags,
        )

    def _row_indices(self, rows: np.ndarray | Sequence[int]) -> np.ndarray:
        if isinstance(rows, np.ndarray) and rows.dtype == np.intp and rows.ndim == 1:
            if rows.size and (rows.min() < 0 or rows.max() >= self.num_envs):  # a reset's rows
                raise ValueError(f"rows must be in [0, {self.num_envs - 1}], got {rows}")
            return rows
        rows = np.asarray(rows)
        if rows.dtype == bool:
            if rows.shape != (self.num_envs,):
                raise ValueError(f"a row mask must have shape ({self.num_envs},), got {rows.shape}")
            rows = np.flatnonzero(rows)
        rows = rows.astype(np.intp).reshape(-1)
        if len(rows) and (rows.min() < 0 or rows.max() >= self.num_envs):
            raise ValueError(f"rows must be in [0, {self.num_envs - 1}], got {rows}")
        return rows

    def _write(self, rows: np.ndarray, table: np.ndarray, caps: tuple[int, int, int, int]) -> None:
        """Store table rows for ``rows`` and write them into the padded arrays
        (:func:`dvsa_gym.scenarios.kernels.write_rows`), growing the arrays first if needed."""
        if caps != self._caps:
            grown = tuple(max(a, b) for a, b in zip(caps, self._caps, strict=True))
            if grown != caps:  # a narrower table: move it to the stored layout
                table = _widen(table, caps, grown)
            if grown != self._caps:
                self._allocate(grown)
                self._table[rows] = table
                rows, table = self._rows, self._table
        if rows is not self._rows:
            self._table[rows] = table
        scenario_kernels.write_rows(
            np.ascontiguousarray(rows, dtype=np.intp),
            np.ascontiguousarray(table),
            *self._writer_arrays()[1:],
        )
        self._update_flags()

    def _update_flags(self) -> None:
        """The schedule columns in use (from ``_flags``, which the writer keeps up to date)."""
        in_use = self._flags[0]
        self._requests_in_use, self._events_in_use = int(in_use[0]), int(in_use[1])

    @property
    def _disturbance_columns(self) -> dict[str, list[tuple[int, bool]]]:
        """Per side, the disturbance columns some row has used, each with whether it held a
        sine (for the NumPy look-ups; the compiled refills loop over every column)."""
        _, used, sine = self._flags
        return {
            side: [(j, bool(sine[k, j])) for j in range(used.shape[1]) if used[k, j]]
            for k, side in enumerate(("motor", "load"))
        }

    # ------------------------------------------------------------------ queries
    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        """The scenario of each row (built from the table where a row was set by
        :meth:`set_table`)."""
        return tuple(self.scenario_of(row) for row in range(self.num_envs))

    def scenario_of(self, row: int) -> Scenario:
        """The scenario of one row (built from the table where it was set by
        :meth:`set_table`, then kept)."""
        scenario = self._scenarios[row]
        if scenario is None:
            name, description = self._names[row]
            scenario = tables.scenario_of(self._table[row], self._caps, name, description)
            self._scenarios[row] = scenario
        return scenario

    @property
    def has_contact_events(self) -> bool:
        """False only when no row written so far had a contact event (then every row's contact
        state stays at its initial value)."""
        return self._events_in_use > 0

    def __len__(self) -> int:
        return self.num_envs

    def _times(self, t: np.ndarray, ndim: tuple[int, ...]) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.ndim not in ndim or t.shape[0] != self.num_envs:
            shapes = " or ".join(["(N,)", "(N, k)"][d - 1] for d in ndim)
            raise ValueError(f"t must have shape {shapes} with N = {self.num_envs}, got {t.shape}")
        return t

    def reference(self, t: np.ndarray) -> np.ndarray:
        """Torque reference r(t) [Nm], same shape as ``t`` ((N,) or (N, k)).

        Row i is evaluated at the times ``t[i]`` with its own scenario, Eqs. (S1)-(S4): 0 before
        the first segment, each segment until the next one starts.
        """
        t = self._times(t, (1, 2))
        return self.reference_rows(None, t)

    def reference_rows(self, subset: np.ndarray | None, t: np.ndarray) -> np.ndarray:
        """As :meth:`reference` for the rows ``subset`` (int indices; None = all rows) only:
        ``t`` has shape (len(subset),) or (len(subset), k). Used for partial window refills."""
        t = np.asarray(t, dtype=float)
        n = self.num_envs if subset is None else len(subset)
        if t.ndim not in (1, 2) or t.shape[0] != n:
            raise ValueError(f"t must have shape ({n},) or ({n}, k), got {t.shape}")
        shape = t.shape
        t = t.reshape(n, -1)
        starts = self._piece_start if subset is None else self._piece_start[:, subset]
        row_base = self._row_base if subset is None else self._row_base[subset]
        earliest, latest = (t[:, 0], t[:, 0]) if t.shape[1] == 1 else (t.min(1), t.max(1))
        first = (starts <= earliest).sum(axis=0)
        straddled = (starts <= latest).sum(axis=0) - first
        # Which terms of Eq. (S5) the pieces that each row's times reach use.
        base = row_base + first
        slope = np.zeros(n, dtype=bool)
        wave = np.zeros(n, dtype=bool)
        sweep = np.zeros(n, dtype=bool)
        _, a1, A, _, _, b2 = self._flat
        for q in range(int(straddled.max()) + 1):
            piece = base + np.minimum(q, straddled)
            slope |= a1[piece] != 0.0
            wave |= A[piece] != 0.0
            sweep |= b2[piece] != 0.0
        # Evaluate each group of rows (in one piece or straddling; with or without a wave)
        # with only the terms it needs.
        out = None
        for steady in (True, False):
            for with_wave in (False, True):
                rows = np.flatnonzero(((straddled == 0) == steady) & (wave == with_wave))
                if rows.size == 0:
                    continue
                everything = rows.size == n
                t_rows = t if everything else t[rows]
                index = base[rows, None]
                if not steady:
                    index = index + self._count_straddled(t_rows, starts, first, straddled, rows)
                value = self._evaluate(
                    t_rows,
                    index,
                    slope=bool(slope[rows].any()),
                    wave=with_wave,
                    sweep=bool(sweep[rows].any()),
                )
                if everything:
                    return value.reshape(shape)
                if out is None:
                    out = np.empty(t.shape)
                out[rows] = value
        return out.reshape(shape)

    @staticmethod
    def _count_straddled(
        t: np.ndarray, starts: np.ndarray, first: np.ndarray, straddled: np.ndarray, rows
    ) -> np.ndarray:
        """Number of the straddled piece starts <= t, for the times ``t`` (n, k) of ``rows``."""
        count = np.zeros(t.shape, dtype=np.int8)
        first, straddled = first[rows], straddled[rows]
        no_start = starts.shape[0] - 1  # the inf row
        for q in range(int(straddled.max())):
            start = starts[np.where(q < straddled, first + q, no_start), rows]
            count += (t >= start[:, None]).view(np.int8)
        return count

    def _evaluate(
        self, t: np.ndarray, index: np.ndarray, slope: bool, wave: bool, sweep: bool
    ) -> np.ndarray:
        """Eq. (S5) at times ``t`` (n, k), with the pieces at the flat ``index`` ((n, 1): one
        piece per row, or (n, k)); the slope, wave and sweep terms only if asked for."""
        a0, a1, A, b0, b1, b2 = self._flat
        if wave:  # A sin(b_0 + b_1 t + b_2 t^2)
            if sweep:
                out = b2[index] * t
                out += b1[index]
                out *= t
            else:
                out = b1[index] * t
            out += b0[index]
            np.sin(out, out=out)
            out *= A[index]
            out += a0[index]
        else:
            out = np.empty(t.shape)
            out[...] = a0[index]
        if slope:
            out += a1[index] * t
        return out

    def requested_level(self, t: np.ndarray) -> np.ndarray:
        """Requested stiffness level of each row at ``t`` (N,): that of the last request with
        t_request <= t, else ``initial_level``. Integers, (N,)."""
        t = self._times(t, (1,))
        level = self.initial_level.copy()
        for j in range(self._requests_in_use):  # requests are in time order
            np.copyto(level, self._request_level[j], where=t >= self._request_t[j])
        return level

    def contact(self, t: np.ndarray) -> np.ndarray:
        """Contact state of each row at ``t`` (N,): that of the last event with t_event <= t,
        else ``initial_contact``. Booleans, (N,)."""
        t = self._times(t, (1,))
        on = self.initial_contact.copy()
        for j in range(self._events_in_use):  # events are in time order
            np.copyto(on, self._event_on[j], where=t >= self._event_t[j])
        return on

    def disturbance(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(d_m, d_l) [Nm] at ``t`` (N,): the sums of the motor-side and the load-side
        disturbances active at t (t_0 <= t < t_0 + duration), Eqs. (S6)-(S7). Two (N,) arrays."""
        t = self._times(t, (1,))
        out = []
        for side in ("motor", "load"):
            arrays = self._disturbance[side]
            total = np.zeros(self.num_envs)
            for j, sine in self._disturbance_columns[side]:
                active = (t >= arrays["start"][j]) & (t < arrays["end"][j])
                if sine:
                    value = arrays["omega"][j] * t
                    value += arrays["phase"][j]
                    np.sin(value, out=value)
                    value *= arrays["amplitude"][j]
                else:
                    value = arrays["amplitude"][j]
                total += value * active
            out.append(total)
        return out[0], out[1]

    def schedules_into(
        self,
        rows: np.ndarray,
        first_column: int,
        window_start: np.ndarray,
        control_period: float,
        windows: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        stop_column: int | None = None,
    ) -> None:
        """:meth:`schedules_rows` of ``rows`` on the control grid, written straight into the
        window columns ``first_column`` ... ``stop_column`` - 1 (default: to the end) of
        ``windows`` = (d_m, d_l, requested_level, contact), each (W, N), whose column c of row
        i is step ``window_start[i] + c`` (:func:`dvsa_gym.kernels.fill_schedules`, one
        compiled pass, the same numbers)."""
        from dvsa_gym import kernels

        sides = self._disturbance_sides
        rows = np.ascontiguousarray(rows, dtype=np.intp)
        parallel = kernels.threaded(rows.size)
        (kernels.fill_schedules_parallel if parallel else kernels.fill_schedules)(
            rows,
            int(first_column),
            window_start,
            float(control_period),
            (self.initial_level, self._request_t, self._request_level),
            (self.initial_contact, self._event_t, self._event_on),
            sides[0],
            sides[1],
            windows,
            windows[0].shape[0] if stop_column is None else int(stop_column),
        )

    def reference_into(
        self,
        rows: np.ndarray,
        first_column: int,
        window_start: np.ndarray,
        control_period: float,
        window: np.ndarray,
        stop_column: int | None = None,
    ) -> None:
        """:meth:`reference_rows` of ``rows`` on the control grid, written straight into the
        window columns ``first_column`` ... ``stop_column`` - 1 (default: to the end) of
        ``window`` (W, N), whose column c of row i is step ``window_start[i] + c``
        (:func:`dvsa_gym.kernels.fill_reference`, one compiled pass, the same numbers)."""
        from dvsa_gym import kernels

        rows = np.ascontiguousarray(rows, dtype=np.intp)
        parallel = kernels.threaded(rows.size)
        (kernels.fill_reference_parallel if parallel else kernels.fill_reference)(
            rows,
            int(first_column),
            window_start,
            float(control_period),
            self._piece_start,
            self._coefficients,
            window,
            window.shape[0] if stop_column is None else int(stop_column),
        )

    def schedules_rows(
        self, subset: np.ndarray, t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(d_m, d_l, requested_level, contact) of the rows ``subset`` at times ``t``
        (len(subset), k): the per-step schedules of :meth:`disturbance`, :meth:`requested_level`
        and :meth:`contact`, sampled for a window of steps at once (same rules)."""
        subset = np.asarray(subset, dtype=np.intp)
        t = np.asarray(t, dtype=float)
        if t.ndim != 2 or t.shape[0] != subset.size:
            raise ValueError(f"t must have shape ({subset.size}, k), got {t.shape}")
        level = np.repeat(self.initial_level[subset, None], t.shape[1], axis=1)
        for j in range(self._requests_in_use):
            np.copyto(
                level,
                self._request_level[j, subset, None],
                where=t >= self._request_t[j, subset, None],
            )
        on = np.repeat(self.initial_contact[subset, None], t.shape[1], axis=1)
        for j in range(self._events_in_use):
            np.copyto(
                on, self._event_on[j, subset, None], where=t >= self._event_t[j, subset, None]
            )
        totals = []
        for side in ("motor", "load"):
            arrays = {k: v[:, subset, None] for k, v in self._disturbance[side].items()}
            total = np.zeros(t.shape)
            for j, sine in self._disturbance_columns[side]:
                active = (t >= arrays["start"][j]) & (t < arrays["end"][j])
                if not sine:
                    total += arrays["amplitude"][j] * active
                    continue
                # sin only on the rows whose sine is on in this window; a step row is
                # A sin(0 t + pi/2) = A exactly, an inactive row adds 0
                wave = (arrays["omega"][j, :, 0] != 0.0) & active.any(axis=1)
                steps = np.flatnonzero(~wave)
                wave = np.flatnonzero(wave)
                if steps.size == len(subset):
                    total += arrays["amplitude"][j] * active
                    continue
                if steps.size:
                    total[steps] += arrays["amplitude"][j, steps] * active[steps]
                value = np.sin(arrays["omega"][j, wave] * t[wave] + arrays["phase"][j, wave])
                value *= arrays["amplitude"][j, wave]
                total[wave] += value * active[wave]
            totals.append(total)
        return totals[0], totals[1], level, on


def _widen(
    table: np.ndarray, caps: tuple[int, int, int, int], wider: tuple[int, int, int, int]
) -> np.ndarray:
    """``table`` (layout of ``caps``) in the layout of the larger capacities ``wider``."""
    out = np.zeros((table.shape[0], tables.layout(wider)[-1]))
    old, new = tables.layout(caps), tables.layout(wider)
    for block in range(4):  # header + segments, requests, events, disturbances
        first_old = 0 if block == 0 else old[block]
        first_new = 0 if block == 0 else new[block]
        width = old[block + 1] - first_old
        out[:, first_new : first_new + width] = table[:, first_old : first_old + width]
    return out
