"""The scenarios of the sealed ``test`` suite: one or more per family of the operating envelope
(docs/envelope.md). No other suite, no training run and no model selection uses them: they are
written here, not registered in ``dvsa_gym.scenarios``, and their names start with ``test-``.

Each entry is (family, scenario). :func:`agents.evaluation.suites.test` turns them into cases
(which sensors, which plants, which seeds); that is where the suite is documented.
"""

from __future__ import annotations

from dvsa_gym.scenarios import (
    ContactEvent,
    Disturbance,
    ReferenceSegment,
    Scenario,
    StiffnessRequest,
)

step, ramp, sine, chirp = (
    ReferenceSegment.step,
    ReferenceSegment.ramp,
    ReferenceSegment.sine,
    ReferenceSegment.chirp,
)


def _scenario(name: str, duration: float, reference, description: str, **fields) -> Scenario:
    return Scenario(
        name=name, duration=duration, reference=tuple(reference), description=description, **fields
    )


STEPS = {0: 0.5, 1: 5.0, 2: 2.0, 3: 3.0}
"""Level -> step size [Nm] of the ``step`` family (sizes the benchmark's 1 Nm does not have)."""
SINES = {0: (5.0, 1.5, 1.0), 1: (50.0, 0.4, 0.0), 2: (20.0, 1.0, -1.0), 3: (40.0, 0.5, 0.5)}
"""Level -> (frequency [Hz], amplitude [Nm], offset [Nm]) of the ``sine`` family."""
CHIRPS = {1: (1.0, 50.0, 0.4, 0.0), 2: (2.0, 60.0, 0.4, 1.0), 3: (1.0, 100.0, 0.25, 0.0)}
"""Level -> (f_0 [Hz], f_1 [Hz], amplitude [Nm], offset [Nm]) of the ``chirp`` family (1 s
sweeps)."""


def level_steps(
    prefix: str, sizes: dict[int, float], duration: float
) -> list[tuple[str, Scenario]]:
    """``step`` scenarios ``<prefix>-step-<level>``: a step to ``sizes[level]`` [Nm] at 0.05 s."""
    return [
        (
            "step",
            _scenario(
                f"{prefix}-step-{level}",
                duration,
                [step(0.0, 0.0), step(0.05, value)],
                f"A {value:g} Nm step at level {level}.",
                initial_level=level,
            ),
        )
        for level, value in sizes.items()
    ]


def level_sines(
    prefix: str, table: dict[int, tuple[float, float, float]], duration: float
) -> list[tuple[str, Scenario]]:
    """``sine`` scenarios ``<prefix>-sine-<level>`` from (frequency, amplitude, offset)."""
    return [
        (
            "sine",
            _scenario(
                f"{prefix}-sine-{level}",
                duration,
                [sine(0.0, amplitude, frequency, offset=offset)],
                f"{amplitude:g} Nm, {frequency:g} Hz sine on a {offset:g} Nm offset, "
                f"level {level}.",
                initial_level=level,
            ),
        )
        for level, (frequency, amplitude, offset) in table.items()
    ]


def level_chirps(
    prefix: str, table: dict[int, tuple[float, float, float, float]], duration: float
) -> list[tuple[str, Scenario]]:
    """``chirp`` scenarios ``<prefix>-chirp-<level>`` from (f_0, f_1, amplitude, offset): one
    sweep over the whole ``duration``."""
    return [
        (
            "chirp",
            _scenario(
                f"{prefix}-chirp-{level}",
                duration,
                [chirp(0.0, amplitude, f0, f1, duration, offset=offset)],
                f"{amplitude:g} Nm chirp {f0:g} -> {f1:g} Hz over {duration:g} s on "
                f"{offset:g} Nm, level {level}.",
                initial_level=level,
            ),
        )
        for level, (f0, f1, amplitude, offset) in table.items()
    ]


def scenarios() -> tuple[tuple[str, Scenario], ...]:
    """(family, scenario) of the sealed suite, in table order."""
    out = level_steps("test", STEPS, 0.8)
    out += [
        (
            "step-reversal",
            _scenario(
                "test-reversal-1",
                0.8,
                [step(0.0, 2.0), step(0.4, -2.0)],
                "+2 Nm, then a reversal to -2 Nm at level 1.",
                initial_level=1,
            ),
        ),
        (
            "step-reversal",
            _scenario(
                "test-reversal-2",
                0.8,
                [step(0.0, -4.0), step(0.4, 1.0)],
                "-4 Nm, then a 5 Nm step up to +1 Nm at level 2.",
                initial_level=2,
            ),
        ),
        (
            "ramp",
            _scenario(
                "test-ramp-1",
                1.0,
                [ramp(0.0, 3.0, 0.4), ramp(0.5, -2.0, 0.3)],
                "Ramp to 3 Nm in 0.4 s, hold, ramp to -2 Nm in 0.3 s, at level 1.",
                initial_level=1,
            ),
        ),
        (
            "ramp",
            _scenario(
                "test-ramp-3",
                1.0,
                [ramp(0.0, -4.5, 0.6), ramp(0.7, 0.0, 0.2)],
                "Ramp to -4.5 Nm in 0.6 s, then back to 0 in 0.2 s, at level 3.",
                initial_level=3,
            ),
        ),
    ]
    out += level_sines("test", SINES, 0.8)
    out += level_chirps("test", CHIRPS, 1.0)
    out += [
        (
            "switch-loaded",
            _scenario(
                "test-switch-hold",
                1.2,
                [step(0.0, 2.0)],
                "2 Nm held; level 0 -> 3 requested at 0.3 s and 3 -> 1 at 0.8 s, both loaded.",
                stiffness=(StiffnessRequest(0.3, 3), StiffnessRequest(0.8, 1)),
                initial_level=0,
            ),
        ),
        (
            "switch-loaded",
            _scenario(
                "test-switch-sine",
                1.0,
                [sine(0.0, 0.5, 2.0, offset=1.0)],
                "0.5 Nm, 2 Hz sine on 1 Nm; level 1 -> 2 requested at 0.4 s.",
                stiffness=(StiffnessRequest(0.4, 2),),
                initial_level=1,
            ),
        ),
        (
            "contact-disturbance",
            _scenario(
                "test-contact-step",
                0.8,
                [step(0.0, 3.0)],
                "In contact: 3 Nm step, a 0.3 Nm load step at 0.4 s, level 0.",
                initial_contact=True,
                disturbances=(Disturbance.step("load", 0.4, 0.3),),
                initial_level=0,
            ),
        ),
        (
            "contact-disturbance",
            _scenario(
                "test-contact-onset",
                1.0,
                [step(0.0, 1.0)],
                "1 Nm in free motion, contact from 0.3 s, a 0.2 Nm 2 Hz load sine and a "
                "0.008 Nm motor step from 0.5 s, level 2.",
                contact=(ContactEvent(0.3, True),),
                disturbances=(
                    Disturbance.sine("load", 0.5, 0.2, 2.0),
                    Disturbance.step("motor", 0.5, 0.008),
                ),
                initial_level=2,
            ),
        ),
    ]
    return tuple(out)
