"""Evaluation cases as runnable scenarios: resolution, ``--scenario`` cases and their JSON record.

The named suites of cases are in :mod:`agents.evaluation.suites`.
"""

from __future__ import annotations

import json
from typing import Any

from agents.evaluation.suites import EvalCase, family_of
from dvsa_gym.scenarios import Scenario, load_scenario
from dvsa_gym.task import MAX_STEPS_PER_EPISODE, episode_steps


def resolve_scenario(case: EvalCase, control_period: float | None = None) -> Scenario:
    """The case's :class:`Scenario` (loaded by name or from its file), levels checked, and, given
    ``control_period``, its length checked against the env's episode cap
    (``max_steps_per_episode``, whose default the runner uses).

    Raises ValueError listing the scenario choices or naming the field (an episode too long for
    the cap included), or FileNotFoundError for a missing file.
    """
    scenario = load_scenario(case.scenario)
    scenario.validate_levels(case.plant.num_levels)
    if control_period is not None:
        episode_steps(
            scenario.duration, control_period, MAX_STEPS_PER_EPISODE, f"scenario {case.name!r}"
        )
    return scenario


def scenario_case(name_or_path: str, nonidealities: str = "realistic", seeds=(0,)) -> EvalCase:
    """An :class:`EvalCase` for one ``--scenario`` value on the nominal plant."""
    scenario = load_scenario(name_or_path)
    is_file = name_or_path != scenario.name
    return EvalCase(
        name=name_or_path if not is_file else f"{scenario.name} ({name_or_path})",
        scenario=scenario if is_file else name_or_path,
        family="custom" if is_file else family_of(name_or_path),
        nonidealities=nonidealities,
        seeds=tuple(seeds),
    )


def case_record(case: EvalCase) -> dict[str, Any]:
    """A JSON-ready description of a case (saved in the run's config)."""
    from dataclasses import asdict

    nonidealities = case.nonidealities
    return {
        "name": case.name,
        "scenario": case.scenario.to_dict()
        if isinstance(case.scenario, Scenario)
        else case.scenario,
        "family": case.family,
        "plant": case.plant_label,
        "plant_params": json.loads(json.dumps(asdict(case.plant))),
        "nonidealities": nonidealities if isinstance(nonidealities, str) else asdict(nonidealities),
        "seeds": list(case.seeds),
    }
