"""The random scenario generator: a new seeded scenario per episode (docs/scenarios.md)."""

from __future__ import annotations

import math

import numpy as np

from dvsa_gym.scenarios.fields import _integer, _positive
from dvsa_gym.scenarios.registry import NUM_PAPER_LEVELS, RANDOM_SCENARIO
from dvsa_gym.scenarios.schema import (
    ContactEvent,
    Disturbance,
    ReferenceSegment,
    Scenario,
    StiffnessRequest,
)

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
RANDOM_LOAD_DISTURBANCE = 0.3
"""Largest |d_l| of a random load-side disturbance [Nm] (1.5 x the registered 0.2 Nm)."""
RANDOM_MOTOR_DISTURBANCE = 0.01
"""Largest |d_m| of a random motor-side disturbance [Nm] (2 % of the 0.5 Nm motor limit)."""


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(np.exp(rng.uniform(np.log(low), np.log(high))))


def _random_segment(
    rng: np.random.Generator, kind: str, t: float, length: float
) -> ReferenceSegment:
    """One random segment of ``kind`` starting at ``t`` that lasts ``length`` seconds."""
    limit = RANDOM_TORQUE_LIMIT
    if kind == "step":
        return ReferenceSegment.step(t, float(rng.uniform(-limit, limit)))
    if kind == "ramp":
        duration = float(rng.uniform(0.2, 1.0) * length)
        return ReferenceSegment.ramp(t, to=float(rng.uniform(-limit, limit)), duration=duration)
    offset = float(rng.uniform(-0.6 * limit, 0.6 * limit))
    amplitude = float(rng.uniform(0.1, 1.0) * min(limit - abs(offset), 0.5 * limit))
    if kind == "sine":
        return ReferenceSegment.sine(
            t,
            amplitude,
            _log_uniform(rng, *RANDOM_SINE_FREQUENCIES),
            offset=offset,
            phase=float(rng.uniform(0.0, 2.0 * math.pi)),
        )
    return ReferenceSegment.chirp(
        t,
        amplitude,
        _log_uniform(rng, *RANDOM_CHIRP_FREQUENCIES),
        _log_uniform(rng, *RANDOM_CHIRP_FREQUENCIES),
        duration=float(rng.uniform(0.5, 1.0) * length),
        offset=offset,
    )


def _random_disturbance(rng: np.random.Generator, side: str, duration: float) -> Disturbance:
    bound = RANDOM_MOTOR_DISTURBANCE if side == "motor" else RANDOM_LOAD_DISTURBANCE
    onset = float(rng.uniform(0.0, 0.8 * duration))
    length = math.inf if rng.random() < 0.5 else float(rng.uniform(0.1, 0.5) * duration)
    if rng.random() < 0.5:
        return Disturbance.step(side, onset, float(rng.uniform(-bound, bound)), length)
    band = (1.0, 20.0) if side == "motor" else (0.5, 5.0)
    return Disturbance.sine(
        side,
        onset,
        float(rng.uniform(0.2, 1.0) * bound),
        _log_uniform(rng, *band),
        phase=float(rng.uniform(0.0, 2.0 * math.pi)),
        duration=length,
    )


def _with_random_schedules(
    rng: np.random.Generator,
    reference: tuple[ReferenceSegment, ...],
    num_levels: int,
    duration: float,
    requests: tuple[int, int],
    name: str,
    description: str,
) -> Scenario:
    """A scenario of ``reference`` with random stiffness requests (``requests`` = the fewest and
    the most, drawn uniformly), contact and disturbances (docs/scenarios.md, "The random
    generator"); the draws of both generators, in one order."""
    initial_level = int(rng.integers(num_levels))
    stiffness = []
    if num_levels > 1:
        low, high = requests
        times = np.sort(rng.uniform(0.1, 0.9, size=int(rng.integers(low, high + 1)))) * duration
        level = initial_level
        for t in times:
            level = int((level + rng.integers(1, num_levels)) % num_levels)
            stiffness.append(StiffnessRequest(float(t), level))

    initial_contact = bool(rng.random() < 0.5)
    contact = ()
    if rng.random() < 0.3:
        contact = (ContactEvent(float(rng.uniform(0.2, 0.8) * duration), not initial_contact),)

    disturbances = ()
    if rng.random() >= 0.3:
        sides = [("motor",), ("load",), ("motor", "load")][int(rng.integers(3))]
        disturbances = tuple(_random_disturbance(rng, side, duration) for side in sides)

    return Scenario(
        name=name,
        duration=duration,
        reference=reference,
        stiffness=tuple(stiffness),
        initial_level=initial_level,
        contact=contact,
        initial_contact=initial_contact,
        disturbances=disturbances,
        description=description,
    )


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
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {rng!r}")
    num_levels = _integer("num_levels", num_levels)
    if num_levels < 1:
        raise ValueError(f"num_levels must be >= 1, got {num_levels}")
    duration = _positive("duration", duration)

    count = int(rng.integers(RANDOM_SEGMENTS[0], RANDOM_SEGMENTS[1] + 1))
    shortest = min(RANDOM_SHORTEST_SEGMENT, duration / (2 * count))
    lengths = shortest + rng.dirichlet(np.ones(count)) * (duration - count * shortest)
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    kinds = rng.choice(
        list(RANDOM_KIND_PROBABILITIES), size=count, p=list(RANDOM_KIND_PROBABILITIES.values())
    )
    reference = tuple(
        _random_segment(rng, str(kind), float(start), float(length))
        for kind, start, length in zip(kinds, starts, lengths, strict=True)
    )

    return _with_random_schedules(
        rng,
        reference,
        num_levels,
        duration,
        requests=(0, 2),
        name=RANDOM_SCENARIO,
        description="Drawn by random_scenario (docs/scenarios.md).",
    )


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
    return min(RANDOM_TORQUE_LIMIT - abs(offset), 0.5 * RANDOM_TORQUE_LIMIT) * min(
        1.0, ENVELOPE_CORNER_FREQUENCY / frequency
    )


def _envelope_segment(
    rng: np.random.Generator, kind: str, t: float, length: float
) -> ReferenceSegment:
    limit = RANDOM_TORQUE_LIMIT
    if kind == "step":
        size = _log_uniform(rng, ENVELOPE_SMALLEST_STEP, limit)
        return ReferenceSegment.step(t, float(size if rng.random() < 0.5 else -size))
    if kind == "ramp":
        duration = float(rng.uniform(0.2, 1.0) * length)
        return ReferenceSegment.ramp(t, to=float(rng.uniform(-limit, limit)), duration=duration)
    offset = float(rng.uniform(-0.6 * limit, 0.6 * limit))
    if kind == "sine":
        frequency = _log_uniform(rng, *ENVELOPE_SINE_FREQUENCIES)
        amplitude = float(rng.uniform(0.1, 1.0) * envelope_amplitude_limit(frequency, offset))
        return ReferenceSegment.sine(
            t, amplitude, frequency, offset=offset, phase=float(rng.uniform(0.0, 2.0 * math.pi))
        )
    f0 = _log_uniform(rng, *ENVELOPE_CHIRP_FREQUENCIES)
    f1 = _log_uniform(rng, *ENVELOPE_CHIRP_FREQUENCIES)
    amplitude = float(rng.uniform(0.1, 1.0) * envelope_amplitude_limit(max(f0, f1), offset))
    return ReferenceSegment.chirp(
        t, amplitude, f0, f1, duration=float(rng.uniform(0.5, 1.0) * length), offset=offset
    )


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
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {rng!r}")
    num_levels = _integer("num_levels", num_levels)
    if num_levels < 1:
        raise ValueError(f"num_levels must be >= 1, got {num_levels}")
    duration = _positive("duration", duration)

    count = int(rng.integers(RANDOM_SEGMENTS[0], RANDOM_SEGMENTS[1] + 1))
    shortest = min(RANDOM_SHORTEST_SEGMENT, duration / (2 * count))
    lengths = shortest + rng.dirichlet(np.ones(count)) * (duration - count * shortest)
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    kinds = rng.choice(
        list(ENVELOPE_KIND_PROBABILITIES),
        size=count,
        p=list(ENVELOPE_KIND_PROBABILITIES.values()),
    )
    reference = tuple(
        _envelope_segment(rng, str(kind), float(start), float(length))
        for kind, start, length in zip(kinds, starts, lengths, strict=True)
    )

    return _with_random_schedules(
        rng,
        reference,
        num_levels,
        duration,
        requests=ENVELOPE_REQUESTS,
        name=ENVELOPE_SCENARIO,
        description="Drawn by envelope_scenario (docs/envelope.md).",
    )


def draw_scenario(
    name: str, rng: np.random.Generator, num_levels: int = NUM_PAPER_LEVELS, duration: float = 2.0
) -> Scenario:
    """A scenario from the generator ``name`` (one of :data:`GENERATORS`)."""
    if name == RANDOM_SCENARIO:
        return random_scenario(rng, num_levels, duration)
    if name == ENVELOPE_SCENARIO:
        return envelope_scenario(rng, num_levels, duration)
    raise ValueError(f"unknown scenario generator {name!r}; choose one of {list(GENERATORS)}")
