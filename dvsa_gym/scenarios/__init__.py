"""Scenarios as data: what the joint is asked to do, and what the world does to it.

A :class:`Scenario` is a torque-reference timeline, a stiffness-request schedule, a contact
schedule and a list of disturbances, in SI units: seconds from the episode start, Nm at the joint
for the reference, Nm on the named side for disturbances. Scenarios are frozen dataclasses, read
from and written to JSON, and evaluated for N environments at once by :class:`ScenarioBatch`.
No Gymnasium here: NumPy only.

``docs/scenarios.md`` is the home of the equations implemented here: the reference segments
step, ramp, sine and chirp (Eqs. S1-S4), the piece form that evaluation compiles them to
(Eq. S5), and the disturbances (Eqs. S6-S7); it also documents the JSON format, the registered
scenarios and the random generator's distribution.

Modules: :mod:`~dvsa_gym.scenarios.fields` (field checks, :class:`ScenarioError`),
:mod:`~dvsa_gym.scenarios.schema` (the dataclasses and their JSON dicts),
:mod:`~dvsa_gym.scenarios.files` (by name or file, and the published JSON Schema),
:mod:`~dvsa_gym.scenarios.batch` (:class:`ScenarioBatch`),
:mod:`~dvsa_gym.scenarios.registry` (the named scenarios) and
:mod:`~dvsa_gym.scenarios.generator` (:func:`random_scenario`).
"""

from __future__ import annotations

from dvsa_gym.scenarios.batch import ScenarioBatch
from dvsa_gym.scenarios.fields import (
    FIELD_BOUNDS,
    MAX_DURATION,
    MAX_FREQUENCY,
    MAX_TORQUE,
    ScenarioError,
)
from dvsa_gym.scenarios.files import SCHEMA_PATH, load_scenario, save_scenario
from dvsa_gym.scenarios.generator import (
    ENVELOPE_SCENARIO,
    GENERATORS,
    draw_scenario,
    envelope_scenario,
    random_scenario,
)
from dvsa_gym.scenarios.registry import (
    NUM_PAPER_LEVELS,
    RANDOM_SCENARIO,
    SCENARIO_NAMES,
    SCENARIOS,
    scenario_names,
)
from dvsa_gym.scenarios.schema import (
    ContactEvent,
    Disturbance,
    ReferenceSegment,
    Scenario,
    StiffnessRequest,
)

__all__ = [
    "FIELD_BOUNDS",
    "MAX_DURATION",
    "MAX_FREQUENCY",
    "MAX_TORQUE",
    "SCHEMA_PATH",
    "NUM_PAPER_LEVELS",
    "ContactEvent",
    "Disturbance",
    "RANDOM_SCENARIO",
    "ReferenceSegment",
    "SCENARIOS",
    "SCENARIO_NAMES",
    "Scenario",
    "ScenarioBatch",
    "ScenarioError",
    "StiffnessRequest",
    "load_scenario",
    "random_scenario",
    "envelope_scenario",
    "draw_scenario",
    "GENERATORS",
    "ENVELOPE_SCENARIO",
    "save_scenario",
    "scenario_names",
]
