"""The scenarios of the ``validation-envelope`` suite: model selection over the operating
envelope (docs/envelope.md, "The suites").

One or more per family of the envelope, as in :mod:`agents.evaluation.sealed`, but other
scenarios: other sizes, signs, levels, frequencies and switch times, so that selecting on them
never selects on a ``test`` case. Their names start with ``val-``; like the sealed ones they
are written here, not registered in ``dvsa_gym.scenarios``. Every scenario lasts 1 s, so that
the suite runs as one batch per sensor preset (:class:`agents.residual.validation.FamilyValidator`).

Each entry is (family, scenario). :func:`agents.evaluation.suites.validation_envelope` turns
them into cases (which sensors, which plants, which seeds).
"""

from __future__ import annotations

from agents.evaluation.sealed import level_chirps, level_sines, level_steps
from dvsa_gym.scenarios import (
    ContactEvent,
    Disturbance,
    ReferenceSegment,
    Scenario,
    StiffnessRequest,
)

DURATION = 1.0
"""Length of every scenario of the suite [s]."""

step, ramp = ReferenceSegment.step, ReferenceSegment.ramp

STEPS = {0: 1.5, 1: -3.0, 2: 0.2, 3: 4.0}
"""Level -> step size [Nm] of the ``step`` family (none of them a size of ``test``'s)."""
SINES = {0: (30.0, 0.6, 0.5), 1: (10.0, 1.0, -1.0), 2: (45.0, 0.4, 0.0), 3: (8.0, 2.0, 0.5)}
"""Level -> (frequency [Hz], amplitude [Nm], offset [Nm]) of the ``sine`` family, each within
Eq. (S8)."""
CHIRPS = {0: (5.0, 80.0, 0.25, 0.0), 2: (60.0, 2.0, 0.3, -0.5), 3: (1.0, 50.0, 0.45, 1.0)}
"""Level -> (f_0 [Hz], f_1 [Hz], amplitude [Nm], offset [Nm]) of the ``chirp`` family (one
sweep down), each within Eq. (S8) at its higher frequency."""


def _scenario(name: str, reference, description: str, **fields) -> Scenario:
    return Scenario(
        name=name, duration=DURATION, reference=tuple(reference), description=description, **fields
    )


def scenarios() -> tuple[tuple[str, Scenario], ...]:
    """(family, scenario) of the suite, in table order."""
    out = level_steps("val", STEPS, DURATION)
    out += [
        (
            "step-reversal",
            _scenario(
                "val-reversal-3",
                [step(0.0, 3.0), step(0.5, -1.0)],
                "+3 Nm, then a reversal to -1 Nm at level 3.",
                initial_level=3,
            ),
        ),
        (
            "step-reversal",
            _scenario(
                "val-reversal-0",
                [step(0.0, -2.5), step(0.5, 2.5)],
                "-2.5 Nm, then a 5 Nm step up to +2.5 Nm at level 0.",
                initial_level=0,
            ),
        ),
        (
            "ramp",
            _scenario(
                "val-ramp-2",
                [ramp(0.0, -3.0, 0.3), ramp(0.5, 1.0, 0.4)],
                "Ramp to -3 Nm in 0.3 s, hold, ramp to 1 Nm in 0.4 s, at level 2.",
                initial_level=2,
            ),
        ),
        (
            "ramp",
            _scenario(
                "val-ramp-0",
                [ramp(0.0, 4.0, 0.8)],
                "Ramp to 4 Nm in 0.8 s, then hold, at level 0.",
                initial_level=0,
            ),
        ),
        (
            "step-reversal",
            _scenario(
                "val-reversal-1",
                [step(0.0, -1.5), step(0.5, 3.0)],
                "-1.5 Nm, then a reversal to +3 Nm at level 1.",
                initial_level=1,
            ),
        ),
        (
            "step-reversal",
            _scenario(
                "val-reversal-2",
                [step(0.0, 2.5), step(0.5, -1.5)],
                "+2.5 Nm, then a reversal to -1.5 Nm at level 2.",
                initial_level=2,
            ),
        ),
        (
            "ramp",
            _scenario(
                "val-ramp-1",
                [ramp(0.0, -2.0, 0.4), ramp(0.6, 1.5, 0.3)],
                "Ramp to -2 Nm in 0.4 s, hold, ramp to 1.5 Nm in 0.3 s, at level 1.",
                initial_level=1,
            ),
        ),
        (
            "ramp",
            _scenario(
                "val-ramp-3",
                [ramp(0.0, 3.5, 0.5), ramp(0.7, 0.5, 0.2)],
                "Ramp to 3.5 Nm in 0.5 s, hold, ramp back to 0.5 Nm in 0.2 s, at level 3.",
                initial_level=3,
            ),
        ),
    ]
    out += level_sines("val", SINES, DURATION)
    out += level_chirps("val", CHIRPS, DURATION)
    out += [
        (
            "switch-loaded",
            _scenario(
                "val-switch-hold",
                [step(0.0, -1.5)],
                "-1.5 Nm held; level 3 -> 0 requested at 0.25 s and 0 -> 2 at 0.6 s, loaded.",
                stiffness=(StiffnessRequest(0.25, 0), StiffnessRequest(0.6, 2)),
                initial_level=3,
            ),
        ),
        (
            "switch-loaded",
            _scenario(
                "val-switch-ramp",
                [ramp(0.0, 2.5, 0.6)],
                "A ramp to 2.5 Nm over 0.6 s; level 2 -> 1 requested at 0.45 s.",
                stiffness=(StiffnessRequest(0.45, 1),),
                initial_level=2,
            ),
        ),
        (
            "contact-disturbance",
            _scenario(
                "val-contact-step",
                [step(0.0, -2.0)],
                "In contact: -2 Nm step, a -0.2 Nm load step at 0.5 s, level 3.",
                initial_contact=True,
                disturbances=(Disturbance.step("load", 0.5, -0.2),),
                initial_level=3,
            ),
        ),
        (
            "contact-disturbance",
            _scenario(
                "val-contact-onset",
                [step(0.0, 2.0)],
                "2 Nm in free motion, contact from 0.2 s, a 0.005 Nm 5 Hz motor sine and a "
                "0.15 Nm load step from 0.6 s, level 1.",
                contact=(ContactEvent(0.2, True),),
                disturbances=(
                    Disturbance.sine("motor", 0.3, 0.005, 5.0),
                    Disturbance.step("load", 0.6, 0.15),
                ),
                initial_level=1,
            ),
        ),
    ]
    return tuple(out)
