"""Scenarios as rows of numbers: the table that the compiled generator writes and the batch reads.

A :class:`Scenario` is a tree of frozen dataclasses, which is what people and JSON files deal
with. Compiled code needs flat numbers, so :class:`ScenarioBatch` and the random generators
work on a *scenario table*: one float64 row per scenario, in the layout below. Rows are
converted to :class:`Scenario` objects only when someone asks for one (:func:`scenario_of`), so
a vector env that draws a new scenario at every reset never builds (and validates) the objects.

Layout of a row with capacities ``caps = (S, Q, E, D)`` (segments, stiffness requests, contact
events, disturbances), :func:`layout`:

- header: duration [s], initial_level, initial_contact (0/1), and the counts of segments,
  requests, events and disturbances used;
- S segments of 7: kind (:data:`SEGMENT_KINDS` index), t [s], then the kind's parameters:
  step (value); ramp (start, NaN for "continue", to, duration); sine (amplitude, frequency,
  offset, phase); chirp (amplitude, f0, f1, duration, offset);
- Q requests of 2: t [s], level;
- E contact events of 2: t [s], on (0/1);
- D disturbances of 7: side (:data:`DISTURBANCE_SIDES` index), kind (:data:`DISTURBANCE_KINDS`
  index), t [s], value (step) or amplitude (sine) [Nm], frequency [Hz], phase [rad],
  duration [s] (inf: until the end).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dvsa_gym.scenarios.schema import (
    ContactEvent,
    Disturbance,
    ReferenceSegment,
    Scenario,
    StiffnessRequest,
)

HEADER = 7
"""Columns of the header: duration, initial_level, initial_contact, and the four counts."""
SEGMENT_WIDTH = 7
"""Columns per segment: kind, t and up to five parameters."""
REQUEST_WIDTH = 2
EVENT_WIDTH = 2
DISTURBANCE_WIDTH = 7
SEGMENT_KINDS = ("step", "ramp", "sine", "chirp")
"""Kind codes of the segment column ``kind`` (the index in this tuple)."""
DISTURBANCE_SIDES = ("motor", "load")
DISTURBANCE_KINDS = ("step", "sine")
_SEGMENT_PARAMETERS = {
    "step": ("value",),
    "ramp": ("start", "to", "duration"),
    "sine": ("amplitude", "frequency", "offset", "phase"),
    "chirp": ("amplitude", "f0", "f1", "duration", "offset"),
}
"""The parameters of each segment kind, in their table columns (after kind and t)."""


def layout(caps: tuple[int, int, int, int]) -> tuple[int, int, int, int, int]:
    """(first segment column, first request column, first event column, first disturbance
    column, row width) of a table with capacities ``caps`` = (S, Q, E, D)."""
    segments, requests, events, disturbances = caps
    first_request = HEADER + SEGMENT_WIDTH * segments
    first_event = first_request + REQUEST_WIDTH * requests
    first_disturbance = first_event + EVENT_WIDTH * events
    return (
        HEADER,
        first_request,
        first_event,
        first_disturbance,
        first_disturbance + DISTURBANCE_WIDTH * disturbances,
    )


def capacities(scenarios: Sequence[Scenario]) -> tuple[int, int, int, int]:
    """The smallest (S, Q, E, D) that holds every scenario of ``scenarios``."""
    return (
        max((len(s.reference) for s in scenarios), default=0),
        max((len(s.stiffness) for s in scenarios), default=0),
        max((len(s.contact) for s in scenarios), default=0),
        max((len(s.disturbances) for s in scenarios), default=0),
    )


def table_of(scenarios: Sequence[Scenario], caps: tuple[int, int, int, int]) -> np.ndarray:
    """The (len(scenarios), width) table of ``scenarios`` (each must fit in ``caps``)."""
    first_segment, first_request, first_event, first_disturbance, width = layout(caps)
    table = np.zeros((len(scenarios), width))
    for row, s in zip(table, scenarios, strict=True):
        if any(n > c for n, c in zip(capacities([s]), caps, strict=True)):
            raise ValueError(f"scenario {s.name!r} does not fit the table capacities {caps}")
        row[:HEADER] = (
            s.duration,
            s.initial_level,
            s.initial_contact,
            len(s.reference),
            len(s.stiffness),
            len(s.contact),
            len(s.disturbances),
        )
        for j, segment in enumerate(s.reference):
            names = _SEGMENT_PARAMETERS[segment.kind]
            values = [getattr(segment, name) for name in names]
            values = [math.nan if v is None else v for v in values]
            start = first_segment + SEGMENT_WIDTH * j
            row[start : start + 2 + len(values)] = (
                SEGMENT_KINDS.index(segment.kind),
                segment.t,
                *values,
            )
        for j, request in enumerate(s.stiffness):
            start = first_request + REQUEST_WIDTH * j
            row[start : start + 2] = (request.t, request.level)
        for j, event in enumerate(s.contact):
            start = first_event + EVENT_WIDTH * j
            row[start : start + 2] = (event.t, event.on)
        for j, d in enumerate(s.disturbances):
            start = first_disturbance + DISTURBANCE_WIDTH * j
            sine = d.kind == "sine"
            row[start : start + DISTURBANCE_WIDTH] = (
                DISTURBANCE_SIDES.index(d.side),
                DISTURBANCE_KINDS.index(d.kind),
                d.t,
                d.amplitude if sine else d.value,
                d.frequency if sine else 0.0,
                d.phase if sine else 0.0,
                d.duration,
            )
    return table


def scenario_of(
    row: np.ndarray, caps: tuple[int, int, int, int], name: str, description: str = ""
) -> Scenario:
    """The :class:`Scenario` of one table row (validated by the dataclasses, as any scenario)."""
    first_segment, first_request, first_event, first_disturbance, _ = layout(caps)
    counts = [int(c) for c in row[3:HEADER]]
    reference = []
    for j in range(counts[0]):
        start = first_segment + SEGMENT_WIDTH * j
        kind = SEGMENT_KINDS[int(row[start])]
        names = _SEGMENT_PARAMETERS[kind]
        values = {
            n: float(v) for n, v in zip(names, row[start + 2 : start + 2 + len(names)], strict=True)
        }
        if kind == "ramp" and math.isnan(values["start"]):
            values["start"] = None
        reference.append(ReferenceSegment(kind, float(row[start + 1]), **values))
    stiffness = [
        StiffnessRequest(float(row[k]), int(row[k + 1]))
        for k in range(first_request, first_request + REQUEST_WIDTH * counts[1], REQUEST_WIDTH)
    ]
    contact = [
        ContactEvent(float(row[k]), bool(row[k + 1]))
        for k in range(first_event, first_event + EVENT_WIDTH * counts[2], EVENT_WIDTH)
    ]
    disturbances = []
    for j in range(counts[3]):
        k = first_disturbance + DISTURBANCE_WIDTH * j
        side = DISTURBANCE_SIDES[int(row[k])]
        t, magnitude, frequency, phase, duration = (float(v) for v in row[k + 2 : k + 7])
        if DISTURBANCE_KINDS[int(row[k + 1])] == "sine":
            disturbances.append(Disturbance.sine(side, t, magnitude, frequency, phase, duration))
        else:
            disturbances.append(Disturbance.step(side, t, magnitude, duration))
    return Scenario(
        name=name,
        duration=float(row[0]),
        reference=tuple(reference),
        stiffness=tuple(stiffness),
        initial_level=int(row[1]),
        contact=tuple(contact),
        initial_contact=bool(row[2]),
        disturbances=tuple(disturbances),
        description=description,
    )
