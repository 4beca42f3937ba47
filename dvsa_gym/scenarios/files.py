"""Scenarios by name or from JSON files, and written to them (atomically)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from dvsa_gym.files import atomic_write_text
from dvsa_gym.scenarios.fields import ScenarioError
from dvsa_gym.scenarios.registry import RANDOM_SCENARIO, SCENARIO_NAMES, SCENARIOS
from dvsa_gym.scenarios.schema import Scenario

SCHEMA_PATH = Path(__file__).with_name("scenario.schema.json")
"""The published JSON Schema (draft 2020-12) of a scenario file, for editors and scenario
authors: point a ``"$schema"``-aware editor at it, or validate with ``jsonschema``. It checks
every field; the rules across fields (strictly increasing times, times within ``duration``,
levels below the env's number of levels) are :func:`load_scenario`'s (docs/scenarios.md)."""


def load_scenario(name_or_path: str | os.PathLike | Scenario) -> Scenario:
    """A registered scenario by name, or the scenario stored in a ``.json`` file (a
    :class:`Scenario` is returned as it is).

    Raises ValueError listing the choices for an unknown name, a ValueError for ``"random"``
    (a generator, see :func:`random_scenario`), a ValueError naming the file and the field for a
    malformed file, and FileNotFoundError for a path that does not exist.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    text = os.fspath(name_or_path)
    if text in SCENARIOS:
        return SCENARIOS[text]
    if text == RANDOM_SCENARIO:
        raise ValueError(
            "'random' is a generator, not a fixed scenario: call "
            "random_scenario(rng, num_levels, duration), or pass scenario='random' to the env "
            "(which draws a new one with its np_random at every reset)"
        )
    if text == "random-envelope":
        raise ValueError(
            "'random-envelope' is a generator, not a fixed scenario: call "
            "envelope_scenario(rng, num_levels, duration), or pass scenario='random-envelope' "
            "to the env (which draws a new one with its np_random at every reset)"
        )
    path = Path(text)
    if not (path.suffix == ".json" or os.sep in text or "/" in text or path.exists()):
        raise ValueError(
            f"unknown scenario {text!r}; choose one of {list(SCENARIO_NAMES)} or give the path "
            "of a .json file"
        )
    if not path.is_file():
        raise FileNotFoundError(f"scenario file {text!r} does not exist")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"scenario file {text!r} is not valid JSON: {error}") from None
    try:
        return Scenario.from_dict(data)
    except ScenarioError as error:
        raise ValueError(f"scenario file {text!r}: {error}") from None


def save_scenario(scenario: Scenario, path: str | os.PathLike) -> None:
    """Write ``scenario`` as JSON (docs/scenarios.md) to ``path``, atomically: the text goes to a
    temporary file in the same folder, which then replaces ``path`` in one step (os.replace), so
    a reader never sees half a file."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"save_scenario needs a Scenario, got {scenario!r}")
    text = json.dumps(scenario.to_dict(), indent=2, allow_nan=False) + "\n"
    atomic_write_text(path, text)
