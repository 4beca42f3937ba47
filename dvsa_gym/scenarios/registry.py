"""The registered scenarios: the paper's Fig. 7 steps and Fig. 8 application, and their
disturbance and contact variants (docs/scenarios.md)."""

from __future__ import annotations

import types
from collections.abc import Mapping

from dvsa_gym.scenarios.schema import (
    Disturbance,
    ReferenceSegment,
    Scenario,
    StiffnessRequest,
)

NUM_PAPER_LEVELS = 4
"""Stiffness levels of the registered scenarios (DVSAParams' ``paper`` preset, Fig. 7)."""

STEP_DURATION = 1.0
"""Length of the ``step-<L>`` scenarios [s]: Fig. 7 shows 1 s of each step response."""
PAPER_APPLICATION_DURATION = 10.0
"""Length of ``paper-application`` [s]: Fig. 8's time axis."""

LOAD_STEP_DISTURBANCE = 0.2
"""d_l [Nm] of the disturbance variants: 20 % of the 1 Nm step, 5 % of Fig. 8's 4 Nm plateau;
small beside the 10 Nm that the motor (0.5 Nm through N = 20) can put on the joint."""
MOTOR_SINE_AMPLITUDE = 0.005
"""A of d_m [Nm] of the disturbance variants: 1 % of the 0.5 Nm motor torque limit (about
0.1 Nm at the joint), like a cogging or commutation ripple."""
MOTOR_SINE_FREQUENCY = 5.0
"""f of d_m [Hz]: a tenth of the lowest free resonance (52 Hz at level 0, Eq. M7), where a torque
controller has the gain to reject it."""
STEP_DISTURBANCE_ONSET = 0.5
"""t_0 [s] of the load step in ``step-<L>-disturbance``: half-way, after the step has settled."""
PAPER_DISTURBANCE_ONSET = 2.0
"""t_0 [s] of the load step in ``paper-application-disturbance``: on the 4 Nm plateau, 2 s
after the step and 2 s before the ramp, so its rejection is seen on a constant reference."""


def _step(level: int) -> Scenario:
    return Scenario(
        name=f"step-{level}",
        duration=STEP_DURATION,
        reference=(ReferenceSegment.step(0.0, 1.0),),
        initial_level=level,
        description=f"0 -> 1 Nm step at t = 0 at stiffness level {level} (paper Fig. 7).",
    )


def _paper_application() -> Scenario:
    return Scenario(
        name="paper-application",
        duration=PAPER_APPLICATION_DURATION,
        reference=(
            ReferenceSegment.step(0.0, 4.0),
            ReferenceSegment.ramp(4.0, to=0.0, duration=1.0),
            ReferenceSegment.step(7.0, 5.0),
        ),
        stiffness=(StiffnessRequest(6.8, NUM_PAPER_LEVELS - 1),),
        initial_level=0,
        description=(
            "Paper Fig. 8: 4 Nm step at 0 s, ramp to 0 Nm over 4-5 s, request for the stiffest "
            "level at 6.8 s, 5 Nm step at 7 s."
        ),
    )


def _with_disturbance(base: Scenario, onset: float) -> Scenario:
    return base.replace(
        name=f"{base.name}-disturbance",
        disturbances=(
            Disturbance.step("load", onset, LOAD_STEP_DISTURBANCE),
            Disturbance.sine("motor", 0.0, MOTOR_SINE_AMPLITUDE, MOTOR_SINE_FREQUENCY),
        ),
        description=(
            f"{base.description} Plus a {LOAD_STEP_DISTURBANCE} Nm load-side step from "
            f"{onset} s and a {MOTOR_SINE_AMPLITUDE} Nm, {MOTOR_SINE_FREQUENCY} Hz motor-side "
            "sine throughout."
        ),
    )


def _with_contact(base: Scenario) -> Scenario:
    return base.replace(
        name=f"{base.name}-contact",
        initial_contact=True,
        description=f"{base.description} In contact with the stiff environment throughout.",
    )


def _registry() -> dict[str, Scenario]:
    bases = [(_step(level), STEP_DISTURBANCE_ONSET) for level in range(NUM_PAPER_LEVELS)]
    bases.append((_paper_application(), PAPER_DISTURBANCE_ONSET))
    scenarios = [base for base, _ in bases]
    scenarios += [_with_disturbance(base, onset) for base, onset in bases]
    scenarios += [_with_contact(base) for base, _ in bases]
    return {scenario.name: scenario for scenario in scenarios}


SCENARIOS: Mapping[str, Scenario] = types.MappingProxyType(_registry())
"""The fixed registered scenarios by name (docs/scenarios.md lists their values)."""
RANDOM_SCENARIO = "random"
"""The name of the generator: not a fixed scenario; the env draws :func:`random_scenario` with its
own ``np_random`` at every reset."""
SCENARIO_NAMES: tuple[str, ...] = (*SCENARIOS, RANDOM_SCENARIO)
"""Every name the env's ``scenario=`` accepts: the fixed ones of :data:`SCENARIOS` and
``"random"``."""


def scenario_names() -> list[str]:
    """Every name the env accepts (:data:`SCENARIO_NAMES`), ``"random"`` last."""
    return list(SCENARIO_NAMES)
