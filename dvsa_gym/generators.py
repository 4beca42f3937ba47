"""Per-row random Generators whose sensor noise is drawn in compiled code, bit for bit NumPy's.

Every row of a batch draws from its own ``numpy.random.Generator`` (so that row i of a vector env
equals a single env seeded alike), and drawing the realistic preset's noise one Generator call
per row was the largest cost of a long vector run (README, "Speed"). :class:`RowGenerators`
holds those Generators and draws the noise blocks of many rows in one compiled call, on a copy of
each PCG64 state, with NumPy's own algorithms (docs/model.md, "Sensor noise streams"):

- PCG64 (XSL-RR 128/64): ``s <- s * M + inc (mod 2^128)``, output ``rotr64(hi(s) ^ lo(s),
  hi(s) >> 58)``, Eq. (N1);
- ``standard_normal``: NumPy's 256-level ziggurat (``random_standard_normal``), with NumPy's
  tables as numba ships them for its own Generator support, Eq. (N2).

So the draws, and the Generators' states afterwards, are exactly what ``standard_normal`` would
have given (``tests/test_generators.py`` checks both against NumPy). A row's Generator is brought
up to date whenever it is taken out (``generators[i]``, iteration), so any other draw from it
(a scenario, randomized parameters) continues the same stream. Generators of other bit
generators, or a NumPy/numba without these tables, fall back to one ``standard_normal`` call per
row, with the same result.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

try:  # NumPy's ziggurat tables, as numba mirrors them (numba.np.random, NumPy's Generator API)
    from numba.np.random._constants import (
        fi_double,
        ki_double,
        wi_double,
        ziggurat_nor_inv_r,
        ziggurat_nor_r,
    )

    _KI = np.ascontiguousarray(ki_double, dtype=np.uint64)
    _WI = np.ascontiguousarray(wi_double, dtype=np.float64)
    _FI = np.ascontiguousarray(fi_double, dtype=np.float64)
    _NOR_R, _NOR_INV_R = float(ziggurat_nor_r), float(ziggurat_nor_inv_r)
    TABLES = True
except ImportError:  # pragma: no cover - depends on numba's layout
    _KI, _WI, _FI = np.zeros(256, np.uint64), np.zeros(256), np.zeros(256)
    _NOR_R = _NOR_INV_R = 0.0
    TABLES = False
"""Whether NumPy's ziggurat tables were found (else :class:`RowGenerators` draws with NumPy).
The kernels read them as globals, which numba compiles in as constants."""

_MULTIPLIER = 0x2360ED051FC65DA44385DF649FCCF645
"""PCG64's 128-bit multiplier M of Eq. (N1)."""
_S8, _S11, _S58 = np.uint64(8), np.uint64(11), np.uint64(58)
_ONE, _SIXTY_THREE, _SIXTY_FOUR = np.uint64(1), np.uint64(63), np.uint64(64)
_BYTE = np.uint64(0xFF)
_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
_DOUBLE_UNIT = 1.0 / 9007199254740992.0
"""2^-53: a uint64's top 53 bits to [0, 1), NumPy's ``next_double``."""
STATE_WORDS = 4
"""Columns of :attr:`RowGenerators.states`: PCG64 state (high, low), increment (high, low)."""


@intrinsic
def _pcg64_step(typingctx, hi, lo, inc_hi, inc_lo):
    """The state update of Eq. (N1), s <- s * M + inc (mod 2^128), on (high, low) uint64 words,
    as one 128-bit LLVM multiply-add: (new high, new low)."""
    u64 = types.uint64
    signature = types.UniTuple(u64, 2)(u64, u64, u64, u64)

    def codegen(context, builder, sig, args):
        i64, i128 = ir.IntType(64), ir.IntType(128)
        shift = ir.Constant(i128, 64)

        def join(high, low):
            return builder.or_(
                builder.shl(builder.zext(high, i128), shift), builder.zext(low, i128)
            )

        state = builder.add(
            builder.mul(join(args[0], args[1]), ir.Constant(i128, _MULTIPLIER)),
            join(args[2], args[3]),
        )
        high = builder.trunc(builder.lshr(state, shift), i64)
        return context.make_tuple(builder, sig.return_type, (high, builder.trunc(state, i64)))

    return signature, codegen


@njit(cache=True, inline="always")
def _next_uint64(hi, lo, inc_hi, inc_lo):
    """One PCG64 draw, Eq. (N1): (output, new state high, new state low)."""
    hi, lo = _pcg64_step(hi, lo, inc_hi, inc_lo)
    x = hi ^ lo
    rot = hi >> _S58
    return (x >> rot) | (x << ((_SIXTY_FOUR - rot) & _SIXTY_THREE)), hi, lo


@njit(cache=True, inline="always")
def _next_double(hi, lo, inc_hi, inc_lo):
    r, hi, lo = _next_uint64(hi, lo, inc_hi, inc_lo)
    return float(np.int64(r >> _S11)) * _DOUBLE_UNIT, hi, lo


@njit(cache=True, inline="always")
def _layer_draw(hi, lo, inc_hi, inc_lo):
    """One draw of Eq. (N2)'s layer test: of the uint64 r, the 52-bit magnitude rabs (bits
    9-60), the layer idx (the low byte) and the candidate x = +-rabs w_idx (the sign is bit 8),
    with the new state."""
    r, hi, lo = _next_uint64(hi, lo, inc_hi, inc_lo)
    idx = r & _BYTE
    r = r >> _S8
    rabs = (r >> _ONE) & _MANTISSA
    x = float(np.int64(rabs)) * _WI[idx]  # rabs < 2^52: the signed conversion is exact
    if r & _ONE:
        x = -x
    return rabs, idx, x, hi, lo


@njit(cache=True, inline="always")
def _standard_normal(hi, lo, inc_hi, inc_lo):
    """NumPy's ``random_standard_normal``, Eq. (N2): (x, new state high, new state low). The
    first layer test, which ends 99.3 % of draws, is inlined; the rest is
    :func:`_standard_normal_rest`."""
    rabs, idx, x, hi, lo = _layer_draw(hi, lo, inc_hi, inc_lo)
    if rabs < _KI[idx]:
        return x, hi, lo
    return _standard_normal_rest(rabs, idx, x, hi, lo, inc_hi, inc_lo)


@njit(cache=True)
def _standard_normal_rest(rabs, idx, x, hi, lo, inc_hi, inc_lo):
    """The rest of Eq. (N2) after a first draw (rabs, idx, x) that missed its layer's core."""
    while True:
        if idx == 0:  # the tail beyond r, Marsaglia's method
            while True:
                u, hi, lo = _next_double(hi, lo, inc_hi, inc_lo)
                xx = -_NOR_INV_R * np.log1p(-u)
                u, hi, lo = _next_double(hi, lo, inc_hi, inc_lo)
                yy = -np.log1p(-u)
                if yy + yy > xx * xx:
                    if (rabs >> _S8) & _ONE:
                        return -(_NOR_R + xx), hi, lo
                    return _NOR_R + xx, hi, lo
        else:  # the wedge of layer idx
            u, hi, lo = _next_double(hi, lo, inc_hi, inc_lo)
            if (_FI[idx - _ONE] - _FI[idx]) * u + _FI[idx] < np.exp(-0.5 * x * x):
                return x, hi, lo
        rabs, idx, x, hi, lo = _layer_draw(hi, lo, inc_hi, inc_lo)  # rejected: draw again
        if rabs < _KI[idx]:
            return x, hi, lo


@njit(cache=True)
def standard_normal_rows(states, rows, out):
    """``out[r] = Generator_{rows[r]}.standard_normal(out[r].shape)`` (C order) for every r, on
    ``states`` (N, 4) uint64, which advance as the Generators would."""
    flat = out.reshape(out.shape[0], -1)
    for r in range(rows.shape[0]):
        i = rows[r]
        hi, lo, inc_hi, inc_lo = states[i, 0], states[i, 1], states[i, 2], states[i, 3]
        for k in range(flat.shape[1]):
            flat[r, k], hi, lo = _standard_normal(hi, lo, inc_hi, inc_lo)
        states[i, 0], states[i, 1] = hi, lo


@njit(cache=True, inline="always")
def _ring_row(states, i, ring, slot):
    """Row i's block of :func:`standard_normal_ring_rows`."""
    size = ring.shape[0]
    hi, lo, inc_hi, inc_lo = states[i, 0], states[i, 1], states[i, 2], states[i, 3]
    for k in range(size):
        position = (slot + size - 1 - k) % size
        for c in range(ring.shape[2]):
            ring[position, i, c], hi, lo = _standard_normal(hi, lo, inc_hi, inc_lo)
    states[i, 0], states[i, 1] = hi, lo


@njit(cache=True)
def standard_normal_ring_rows(states, rows, ring, slot):
    """For every r, row i = rows[r] draws ``Generator_i.standard_normal((B, C))`` (C order) and
    its entry k goes straight to ``ring[(slot + B - 1 - k) % B, i]`` of the (B, N, C) ring: the
    layout :func:`dvsa_gym.kernels.place_noise` writes, without the block in between."""
    for r in range(rows.shape[0]):
        _ring_row(states, rows[r], ring, slot)


@njit(cache=True, parallel=True)
def standard_normal_ring_rows_parallel(states, rows, ring, slot):
    """:func:`standard_normal_ring_rows`, its rows shared among numba's threads."""
    for r in prange(rows.shape[0]):
        _ring_row(states, rows[r], ring, slot)


@njit(cache=True)
def random_rows(states, rows, out):
    """``out[r] = Generator_{rows[r]}.random(out.shape[1])`` for every r, on ``states``: NumPy's
    ``random`` for PCG64, (output >> 11) 2^-53 (docs/model.md, "Sensor noise streams")."""
    for r in range(rows.shape[0]):
        i = rows[r]
        hi, lo, inc_hi, inc_lo = states[i, 0], states[i, 1], states[i, 2], states[i, 3]
        for k in range(out.shape[1]):
            out[r, k], hi, lo = _next_double(hi, lo, inc_hi, inc_lo)
        states[i, 0], states[i, 1] = hi, lo


@njit(cache=True)
def raw_rows(states, rows, out):
    """``out[r] = Generator_{rows[r]}.bit_generator.random_raw(out.shape[1])`` for every r, on
    ``states``."""
    for r in range(rows.shape[0]):
        i = rows[r]
        hi, lo, inc_hi, inc_lo = states[i, 0], states[i, 1], states[i, 2], states[i, 3]
        for k in range(out.shape[1]):
            out[r, k], hi, lo = _next_uint64(hi, lo, inc_hi, inc_lo)
        states[i, 0], states[i, 1] = hi, lo


_WORD = (1 << 64) - 1


class RowGenerators(Sequence):
    """N ``numpy.random.Generator``, one per row, that draw blocks of standard normals for many
    rows in one compiled call (:meth:`standard_normal_rows`) with NumPy's exact stream.

    It is a ``Sequence`` of the Generators: ``generators[i]`` returns row i's Generator with its
    state brought up to date, so it can be drawn from as usual; ``generators[i] = g`` replaces
    it. While a row's newest state is only in :attr:`states` its Generator is behind; nothing
    else should hold on to it across a compiled draw.

    Args:
        generators: one Generator per row.
    """

    def __init__(self, generators: Iterable[np.random.Generator]) -> None:
        self._generators = list(generators)
        for i, generator in enumerate(self._generators):
            if not isinstance(generator, np.random.Generator):
                raise TypeError(
                    f"generators[{i}] must be a numpy.random.Generator, got {generator!r}"
                )
        n = len(self._generators)
        self.states = np.zeros((n, STATE_WORDS), dtype=np.uint64)
        """Each row's PCG64 state and increment, valid where :attr:`_ahead` or just loaded."""
        self._ahead = np.zeros(n, dtype=np.bool_)
        """Rows whose newest state is in :attr:`states` (their Generator is behind)."""
        self.compiled = TABLES and all(
            type(g.bit_generator) is np.random.PCG64 for g in self._generators
        )
        """Whether draws run in compiled code (every Generator is PCG64), else one NumPy call
        per row."""

    def __len__(self) -> int:
        return len(self._generators)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        i = int(index)
        if self._ahead[i]:
            self._store(i)
        return self._generators[i]

    def __iter__(self) -> Iterator[np.random.Generator]:
        for i in range(len(self)):
            yield self[i]

    def __setitem__(self, index: int, generator: np.random.Generator) -> None:
        if not isinstance(generator, np.random.Generator):
            raise TypeError(
                f"generators[{index}] must be a numpy.random.Generator, got {generator!r}"
            )
        self._generators[index] = generator
        self._ahead[index] = False
        self.compiled = self.compiled and type(generator.bit_generator) is np.random.PCG64

    def __getstate__(self) -> dict:
        self.synchronize()
        return self.__dict__.copy()

    def synchronize(self) -> None:
        """Bring every Generator up to date (before handing them elsewhere)."""
        for i in np.flatnonzero(self._ahead).tolist():
            self._store(i)

    def _store(self, i: int) -> None:
        bit_generator = self._generators[i].bit_generator
        state = bit_generator.state
        hi, lo = self.states[i, 0], self.states[i, 1]
        state["state"]["state"] = (int(hi) << 64) | int(lo)
        bit_generator.state = state
        self._ahead[i] = False

    def _load(self, rows: np.ndarray) -> None:
        for i in rows[~self._ahead[rows]].tolist():
            state = self._generators[i].bit_generator.state["state"]
            s, inc = state["state"], state["inc"]
            self.states[i] = (s >> 64, s & _WORD, inc >> 64, inc & _WORD)
        self._ahead[rows] = True

    def states_of(self, rows: np.ndarray) -> np.ndarray:
        """:attr:`states` with the newest state of every one of ``rows`` (R,) intp in it, for
        a compiled draw on them (their Generators are behind until taken out). Needs
        :attr:`compiled`."""
        self._load(rows)
        return self.states

    def standard_normal_rows(self, rows: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``self[rows[r]].standard_normal(out=out[r])`` for every r, in one compiled call:
        ``rows`` (R,) distinct row indices, ``out`` (R, ...) float64, C-contiguous."""
        rows = np.ascontiguousarray(rows, dtype=np.intp)
        if rows.ndim != 1 or (rows.size and (rows.min() < 0 or rows.max() >= len(self))):
            raise ValueError(f"rows must be row indices in [0, {len(self) - 1}], got {rows}")
        if not (
            isinstance(out, np.ndarray)
            and out.dtype == np.float64
            and out.flags.c_contiguous
            and out.ndim >= 1
            and out.shape[0] == rows.size
        ):
            raise ValueError(
                f"out must be a C-contiguous float64 array with one block per row "
                f"({rows.size}, ...), got {getattr(out, 'dtype', type(out))} of shape "
                f"{getattr(out, 'shape', None)}"
            )
        return self._draw(rows, out)

    def standard_normal_ring(
        self, rows: np.ndarray, ring: np.ndarray, slot: int, threaded: bool = False
    ) -> None:
        """A block of ``ring.shape[0]`` x C standard normals for each of ``rows`` (R,) intp,
        drawn straight into the (B, N, C) float64 ``ring`` as :func:`standard_normal_ring_rows`
        lays it out, on numba's threads if ``threaded`` (the rows are shared among them: each
        row's block is hundreds of draws, so even a few rows pay); not checked here (the
        simulator's noise refills). Needs :attr:`compiled`."""
        self._load(rows)
        if threaded:
            standard_normal_ring_rows_parallel(self.states, rows, ring, slot)
        else:
            standard_normal_ring_rows(self.states, rows, ring, slot)

    def _draw(self, rows: np.ndarray, out: np.ndarray) -> np.ndarray:
        """:meth:`standard_normal_rows` without the checks (rows (R,) intp, out (R, ...))."""
        if not self.compiled:
            return draw_standard_normal(list(self), rows, out)
        self._load(rows)
        standard_normal_rows(self.states, rows, out)
        return out


def draw_random(
    generators: Sequence[np.random.Generator], rows: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """``generators[rows[r]].random(out=out[r])`` for every r: in one compiled call for
    :class:`RowGenerators` (the rows' Generators stay behind, as after a noise draw), else one
    NumPy call per row (the same numbers). ``rows`` (R,) valid row indices (intp), ``out``
    (R, K) C-contiguous float64, not checked here (a reset's scenario draws)."""
    if isinstance(generators, RowGenerators) and generators.compiled:
        generators._load(rows)
        random_rows(generators.states, rows, out)
        return out
    for block, i in zip(out, np.asarray(rows).tolist(), strict=True):
        generators[i].random(out=block)
    return out


def draw_standard_normal(
    generators: Sequence[np.random.Generator], rows: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """``generators[rows[r]].standard_normal(out=out[r])`` for every r: in one compiled call for
    :class:`RowGenerators`, else one NumPy call per row (the same numbers). For the simulator's
    refills: ``rows`` (R,) valid row indices (intp), ``out`` (R, ...) C-contiguous float64, not
    checked here (:meth:`RowGenerators.standard_normal_rows` checks them)."""
    if isinstance(generators, RowGenerators):
        return generators._draw(rows, out)
    for block, i in zip(out, np.asarray(rows).tolist(), strict=True):
        generators[i].standard_normal(out=block)
    return out


__all__ = [
    "RowGenerators",
    "TABLES",
    "draw_random",
    "draw_standard_normal",
    "random_rows",
    "raw_rows",
    "standard_normal_ring_rows",
    "standard_normal_rows",
]
