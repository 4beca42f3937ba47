"""RowGenerators: per-row sensor noise drawn in compiled code is NumPy's stream, bit for bit."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import dvsa_gym  # noqa: F401
from dvsa_gym.generators import (
    TABLES,
    RowGenerators,
    draw_random,
    draw_standard_normal,
    raw_rows,
)

pytestmark = pytest.mark.skipif(not TABLES, reason="numba does not ship NumPy's ziggurat tables")


def _pair(seeds):
    return RowGenerators(np.random.default_rng(s) for s in seeds), [
        np.random.default_rng(s) for s in seeds
    ]


def test_compiled_pcg64_outputs_are_numpys_raw_outputs():
    generators, reference = _pair(range(5))
    rows = np.arange(5)
    generators._load(rows)
    out = np.empty((5, 4096), dtype=np.uint64)
    raw_rows(generators.states, rows, out)
    for i in rows:
        np.testing.assert_array_equal(out[i], reference[i].bit_generator.random_raw(4096))


def test_compiled_uniforms_are_numpys_random_and_the_stream_goes_on_from_them():
    """A reset's scenario uniforms, drawn in one compiled call for some rows, are what each
    row's Generator.random would give, and the noise drawn after them follows on."""
    generators, reference = _pair([3, 1, 4, 1 << 70])
    rows = np.array([3, 1])
    out = draw_random(generators, rows, np.empty((2, 41)))
    for r, i in enumerate(rows):
        np.testing.assert_array_equal(out[r], reference[i].random(41))
    blocks = generators.standard_normal_rows(np.arange(4), np.empty((4, 8, 3)))
    for i in range(4):
        np.testing.assert_array_equal(blocks[i], reference[i].standard_normal((8, 3)))
        assert generators[i].bit_generator.state == reference[i].bit_generator.state


def test_compiled_standard_normals_are_numpys_including_the_wedges_and_the_tail():
    """2.4M draws per row: every ziggurat path (the layer cores, the wedges and the tail beyond
    r = 3.654) is taken, and every draw and the Generators' states afterwards are NumPy's."""
    generators, reference = _pair([0, 7, 2**40 + 3])
    rows = np.array([2, 0, 1])  # any order
    out = np.empty((3, 800_000, 3))
    draw_standard_normal(generators, rows, out)
    for r, i in enumerate(rows):
        np.testing.assert_array_equal(out[r], reference[i].standard_normal((800_000, 3)))
    assert (np.abs(out) > 3.6541528853610088).sum() > 100  # the tail was drawn
    for i in range(3):
        assert generators[i].bit_generator.state == reference[i].bit_generator.state


def test_a_generator_taken_out_continues_the_stream_and_the_next_block_follows_it():
    generators, reference = _pair(range(4))
    rows = np.arange(4)
    generators.standard_normal_rows(rows, np.empty((4, 256, 3)))
    for g in reference:
        g.standard_normal((256, 3))
    assert generators[1].random() == reference[1].random()  # another draw, from Python
    blocks = np.empty((2, 256, 3))
    generators.standard_normal_rows(rows[1:3], blocks)
    np.testing.assert_array_equal(blocks[0], reference[1].standard_normal((256, 3)))
    np.testing.assert_array_equal(blocks[1], reference[2].standard_normal((256, 3)))
    assert [g.random() for g in generators] == [g.random() for g in reference]


def test_replaced_pickled_and_other_bit_generators_keep_numpys_stream():
    generators, reference = _pair(range(3))
    generators.standard_normal_rows(np.arange(3), np.empty((3, 10, 3)))
    for g in reference:
        g.standard_normal((10, 3))
    generators[2] = np.random.default_rng(99)
    reference[2] = np.random.default_rng(99)
    copy = pickle.loads(pickle.dumps(generators))
    out = np.empty((3, 50, 3))
    copy.standard_normal_rows(np.arange(3), out)
    for i in range(3):
        np.testing.assert_array_equal(out[i], reference[i].standard_normal((50, 3)))

    mixed = RowGenerators([np.random.Generator(np.random.MT19937(5))])
    assert not mixed.compiled
    out = mixed.standard_normal_rows(np.array([0]), np.empty((1, 8)))
    np.testing.assert_array_equal(out[0], np.random.Generator(np.random.MT19937(5)).normal(size=8))
    with pytest.raises(TypeError, match=r"generators\[0\] must be a numpy.random.Generator"):
        mixed[0] = 3
    with pytest.raises(TypeError, match=r"generators\[1\] must be a numpy.random.Generator"):
        RowGenerators([np.random.default_rng(0), 7])


@pytest.mark.parametrize(
    ("rows", "out", "message"),
    [
        ([0, 3], np.empty((2, 8)), r"rows must be row indices in \[0, 2\]"),
        ([-1], np.empty((1, 8)), r"rows must be row indices in \[0, 2\]"),
        ([0, 1], np.empty((3, 8)), r"out must be a C-contiguous float64 array"),
        ([0], np.empty((1, 8), dtype=np.float32), r"out must be a C-contiguous float64 array"),
        ([0, 1], np.empty((8, 2)).T, r"out must be a C-contiguous float64 array"),
    ],
)
def test_bad_rows_or_buffers_are_refused_by_name(rows, out, message):
    generators, _ = _pair(range(3))
    with pytest.raises(ValueError, match=message):
        generators.standard_normal_rows(np.array(rows), out)


def test_vector_env_with_compiled_noise_equals_one_noise_call_per_row():
    """The native vector env (RowGenerators) against the same env whose Generators are a plain
    list (one NumPy call per row and block): identical observations over 600 steps (three
    noise blocks) with rows ending and resetting."""

    def run(plain: bool) -> list[np.ndarray]:
        env = gym.make_vec("DVSA-Torque-v0", num_envs=6, vectorization_mode="vector_entry_point")
        obs, _ = env.reset(seed=3)
        if plain:
            env.unwrapped._rngs = list(env.unwrapped._rngs)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(600):
            action = {
                "motor": rng.uniform(-1, 1, (6, 1)).astype(np.float32),
                "stiffness": rng.integers(0, 4, 6),
            }
            out.append(env.step(action)[0])
        return out

    for a, b in zip(run(False), run(True), strict=True):
        np.testing.assert_array_equal(a, b)
