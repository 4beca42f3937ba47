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

    initial_level = int(rng.integers(num_levels))
    requests = []
    if num_levels > 1:
        times = np.sort(rng.uniform(0.1, 0.9, size=int(rng.integers(0, 3)))) * duration
        level = initial_level
        for t in times:
            level = int((level + rng.integers(1, num_levels)) % num_levels)
            requests.append(StiffnessRequest(float(t), level))

    initial_contact = bool(rng.random() < 0.5)
    contact = ()
    if rng.random() < 0.3:
        contact = (ContactEvent(float(rng.uniform(0.2, 0.8) * duration), not initial_contact),)

    disturbances = ()
    if rng.random() >= 0.3:
        sides = [("motor",), ("load",), ("motor", "load")][int(rng.integers(3))]
        disturbances = tuple(_random_disturbance(rng, side, duration) for side in sides)

    return Scenario(
        name=RANDOM_SCENARIO,
        duration=duration,
        reference=reference,
        stiffness=tuple(requests),
        initial_level=initial_level,
        contact=contact,
        initial_contact=initial_contact,
        disturbances=disturbances,
        description="Drawn by random_scenario (docs/scenarios.md).",
    )
