"""The random scenario generators: a new seeded scenario per episode (docs/scenarios.md,
docs/envelope.md).

The distributions are set by the module constants below and drawn by one compiled function
(:func:`dvsa_gym.scenarios.kernels.draw_rows`) from one block of uniforms per scenario, so a
vector env's reset of R rows costs R Generator calls and one compiled call
(:func:`draw_tables`); :func:`random_scenario` and :func:`envelope_scenario` build the
:class:`Scenario` of one such row.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dvsa_gym.generators import draw_random
from dvsa_gym.scenarios import kernels, tables
from dvsa_gym.scenarios.fields import _integer, _positive
from dvsa_gym.scenarios.kernels import GENERATED_CAPS
from dvsa_gym.scenarios.registry import NUM_PAPER_LEVELS, RANDOM_SCENARIO
from dvsa_gym.scenarios.schema import Scenario

RANDOM_TORQUE_LIMIT = 5.0
"""|r| bound of random references [Nm]: the paper's largest reference (5 Nm, Fig. 8)."""
RANDOM_SINE_FREQUENCIES = (0.5, 10.0)
"""Range of random sine frequencies [Hz] (log-uniform)."""
RANDOM_CHIRP_FREQUENCIES = (0.5, 20.0)
"""Range of random chirp start and end frequencies [Hz] (log-uniform)."""
RANDOM_SEGMENTS = (2, 5)
"""Fewest and most reference segments of a random scenario."""
RANDOM_SHORTEST_SEGMENT = 0.1
"""Shortest random segment [s] (less if ``duration`` is too short for that many segments)."""
RANDOM_KIND_PROBABILITIES = {"step": 0.35, "ramp": 0.25, "sine": 0.2, "chirp": 0.2}
"""How often each reference kind is drawn."""
RANDOM_REQUESTS = (0, 2)
"""Fewest and most stiffness requests of a random scenario."""
RANDOM_LOAD_DISTURBANCE = 0.3
"""Largest |d_l| of a random load-side disturbance [Nm] (1.5 x the registered 0.2 Nm)."""
RANDOM_MOTOR_DISTURBANCE = 0.01
"""Largest |d_m| of a random motor-side disturbance [Nm] (2 % of the 0.5 Nm motor limit)."""


def _generator_constants(envelope: bool) -> np.ndarray:
    """The ``constants`` of :func:`dvsa_gym.scenarios.kernels.draw_rows` for one generator,
    from the module constants (so that they stay the one place the distribution is set)."""
    kinds = ENVELOPE_KIND_PROBABILITIES if envelope else RANDOM_KIND_PROBABILITIES
    assert tuple(kinds) == tables.SEGMENT_KINDS and RANDOM_SEGMENTS[1] <= kernels.MAX_SEGMENTS
    sine = ENVELOPE_SINE_FREQUENCIES if envelope else RANDOM_SINE_FREQUENCIES
    chirp = ENVELOPE_CHIRP_FREQUENCIES if envelope else RANDOM_CHIRP_FREQUENCIES
    requests = ENVELOPE_REQUESTS if envelope else RANDOM_REQUESTS
    assert requests[1] <= kernels.MAX_REQUESTS
    return np.array(
        [
            RANDOM_TORQUE_LIMIT,
            RANDOM_SHORTEST_SEGMENT,
            *RANDOM_SEGMENTS,
            *kinds.values(),
            *sine,
            *chirp,
            ENVELOPE_SMALLEST_STEP,
            ENVELOPE_CORNER_FREQUENCY if envelope else math.inf,
            *requests,
            RANDOM_MOTOR_DISTURBANCE,
            RANDOM_LOAD_DISTURBANCE,
        ],
        dtype=float,
    )


def draw_tables(
    name: str,
    rngs: Sequence[np.random.Generator],
    num_levels: int = NUM_PAPER_LEVELS,
    duration: float = 2.0,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """One scenario of the generator ``name`` per Generator of ``rngs`` (or, with ``rows``
    (R,) intp, of ``rngs[rows]``), as rows of a scenario table with capacities
    :data:`GENERATED_CAPS` (:mod:`dvsa_gym.scenarios.tables`): each Generator gives one block of
    uniforms (``random(UNIFORMS)``; a batch's :class:`~dvsa_gym.generators.RowGenerators` draws
    them in one compiled call, :func:`~dvsa_gym.generators.draw_random`), and one compiled call
    turns the blocks into scenarios (:func:`dvsa_gym.scenarios.kernels.draw_rows`)."""
    num_levels, duration, constants, envelope, width = generator_arguments(
        name, num_levels, duration
    )
    rows = np.arange(len(rngs)) if rows is None else rows
    uniforms = draw_random(rngs, rows, np.empty((rows.size, kernels.UNIFORMS)))
    table = np.empty((rows.size, width))
    kernels.draw_rows(uniforms, num_levels, duration, constants, envelope, table)
    return table


def generator_arguments(
    name: str, num_levels: int = NUM_PAPER_LEVELS, duration: float = 2.0
) -> tuple[int, float, np.ndarray, bool, int]:
    """What :func:`dvsa_gym.scenarios.kernels.draw_rows` needs besides the uniforms, for the
    generator ``name`` (checked): (num_levels, duration [s], constants, envelope, the table
    width of :data:`GENERATED_CAPS`), the ``generator`` of :func:`dvsa_gym.kernels.restart_rows`."""
    if name not in GENERATORS:
        raise ValueError(f"unknown scenario generator {name!r}; choose one of {list(GENERATORS)}")
    num_levels = _integer("num_levels", num_levels)
    if num_levels < 1:
        raise ValueError(f"num_levels must be >= 1, got {num_levels}")
    duration = _positive("duration", duration)
    envelope = name == ENVELOPE_SCENARIO
    width = tables.layout(GENERATED_CAPS)[-1]
    return num_levels, duration, _generator_constants(envelope), envelope, width


def _one(name: str, rng: np.random.Generator, num_levels: int, duration: float) -> Scenario:
    if not isinstance(rng, np.random.Generator):
        function = "envelope_scenario" if name == ENVELOPE_SCENARIO else "random_scenario"
        raise TypeError(f"{function}: rng must be a numpy.random.Generator, got {rng!r}")
    table = draw_tables(name, [rng], num_levels, duration)
    return tables.scenario_of(table[0], GENERATED_CAPS, name, DESCRIPTIONS[name])


def random_scenario(
    rng: np.random.Generator, num_levels: int = NUM_PAPER_LEVELS, duration: float = 2.0
) -> Scenario:
    """Draw a training scenario (docs/scenarios.md, "The random generator"), using only ``rng``.

    - reference: 2-5 segments; the first starts at 0, the others at times that split
      ``duration`` by a flat Dirichlet draw; kinds step/ramp/sine/chirp with probabilities
      0.35/0.25/0.2/0.2; |r| <= 5 Nm; sine 0.5-10 Hz, chirp 0.5-20 Hz (log-uniform);
    - initial level uniform over the levels, then 0-2 requests at uniform times in
      [0.1, 0.9] ``duration``, each for a level other than the one requested before;
    - contact at reset with probability 0.5, toggled once in [0.2, 0.8] ``duration`` with
      probability 0.3;
    - disturbances: none with probability 0.3, else a motor-side one, a load-side one or both
      (equally likely), each a step or a sine, until the end or for 10-50 % of ``duration``.

    Args:
        rng: the only source of randomness (the env's ``np_random``).
        num_levels: number of stiffness levels, >= 1.
        duration: episode length [s], > 0.
    """
    return _one(RANDOM_SCENARIO, rng, num_levels, duration)


# ------------------------------------------------------------------ the operating envelope
ENVELOPE_SCENARIO = "random-envelope"
"""Name of the scenarios :func:`envelope_scenario` draws (a generator, like ``"random"``)."""
GENERATORS = (RANDOM_SCENARIO, ENVELOPE_SCENARIO)
"""Scenario names that are generators: a new scenario is drawn at every reset."""
ENVELOPE_SINE_FREQUENCIES = (0.5, 60.0)
"""Range of envelope sine frequencies [Hz] (log-uniform): the envelope asks for >= 50 Hz."""
ENVELOPE_CHIRP_FREQUENCIES = (0.5, 100.0)
"""Range of envelope chirp start and end frequencies [Hz] (log-uniform)."""
ENVELOPE_KIND_PROBABILITIES = {"step": 0.3, "ramp": 0.2, "sine": 0.25, "chirp": 0.25}
"""How often each reference kind is drawn by :func:`envelope_scenario`."""
ENVELOPE_SMALLEST_STEP = 0.05
"""Smallest |value| of an envelope step [Nm] (the sign is drawn separately)."""
ENVELOPE_CORNER_FREQUENCY = 10.0
"""f_c [Hz] of Eq. (S8): above it the largest sine or chirp amplitude falls as f_c / f."""
ENVELOPE_REQUESTS = (0, 3)
"""Fewest and most stiffness requests of an envelope scenario."""


def envelope_amplitude_limit(frequency: float, offset: float) -> float:
    """**(S8)** The largest sine or chirp amplitude of the envelope at frequency f [Hz] and
    offset [Nm]: A_max = min(5 - |offset|, 2.5) * min(1, f_c / f), f_c =
    :data:`ENVELOPE_CORNER_FREQUENCY`. Why 1/f: above f_c the motor has to drive the beam's
    deflection at a rate that grows with f, and the lowest free resonance is 52 Hz (level 0,
    docs/model.md M7); 0.5 Nm at 50 Hz, 0.25 Nm at 100 Hz."""
    return float(kernels._amplitude_limit(_generator_constants(True), frequency, offset))


def envelope_scenario(
    rng: np.random.Generator, num_levels: int = NUM_PAPER_LEVELS, duration: float = 2.0
) -> Scenario:
    """Draw a scenario of the operating envelope (docs/envelope.md), using only ``rng``.

    As :func:`random_scenario`, with these differences (each a module constant):

    - steps: |value| log-uniform in [0.05, 5] Nm with a random sign (small steps are as likely
      per decade as large ones);
    - sines 0.5-60 Hz and chirps 0.5-100 Hz (log-uniform), amplitudes within Eq. (S8);
    - kinds step/ramp/sine/chirp with probabilities 0.3/0.2/0.25/0.25;
    - 0-3 stiffness requests at uniform times in [0.1, 0.9] ``duration`` (most of them come
      while the joint is loaded, so the supervisor has to unload first).

    Contact, its toggle and the disturbances are drawn as by :func:`random_scenario`. The plant
    (J, B within +/- 40 %) and the sensors (ideal, realistic, noisy; with and without the
    actuation delay) are not part of a scenario: they are the ``envelope-*`` non-ideality
    presets (dvsa_gym/params.py).

    Args:
        rng: the only source of randomness.
        num_levels: number of stiffness levels, >= 1.
        duration: episode length [s], > 0.
    """
    return _one(ENVELOPE_SCENARIO, rng, num_levels, duration)


def draw_scenario(
    name: str, rng: np.random.Generator, num_levels: int = NUM_PAPER_LEVELS, duration: float = 2.0
) -> Scenario:
    """A scenario from the generator ``name`` (one of :data:`GENERATORS`)."""
    return _one(name, rng, num_levels, duration)


DESCRIPTIONS = {
    RANDOM_SCENARIO: "Drawn by random_scenario (docs/scenarios.md).",
    ENVELOPE_SCENARIO: "Drawn by envelope_scenario (docs/envelope.md).",
}
"""The ``description`` of each generator's scenarios."""
