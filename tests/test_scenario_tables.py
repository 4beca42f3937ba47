"""Scenario tables (dvsa_gym/scenarios/tables.py): the flat form that the compiled generators
write and the batch reads. A table row means exactly its Scenario, whichever way it is written."""

from __future__ import annotations

import numpy as np
import pytest

from dvsa_gym.scenarios import SCENARIOS, ScenarioBatch, envelope_scenario, random_scenario, tables
from dvsa_gym.scenarios.generator import DESCRIPTIONS, GENERATORS, draw_tables
from dvsa_gym.scenarios.kernels import GENERATED_CAPS
from dvsa_gym.task import Task, TaskConfig


def _scenarios():
    rng = np.random.default_rng(0)
    drawn = [random_scenario(rng, 4, 2.0) for _ in range(40)]
    drawn += [envelope_scenario(rng, 4, 2.0) for _ in range(40)]
    return [*SCENARIOS.values(), *drawn]


def test_a_table_row_turns_back_into_the_same_scenario():
    scenarios = _scenarios()
    caps = tables.capacities(scenarios)
    table = tables.table_of(scenarios, caps)
    for row, scenario in zip(table, scenarios, strict=True):
        back = tables.scenario_of(row, caps, scenario.name, scenario.description)
        assert back == scenario


def test_a_scenario_that_does_not_fit_the_capacities_is_refused():
    scenario = SCENARIOS["paper-application"]
    with pytest.raises(ValueError, match="does not fit"):
        tables.table_of([scenario], (1, 0, 0, 0))


@pytest.mark.parametrize("name", GENERATORS)
def test_each_row_is_drawn_from_its_own_generator_only(name):
    """draw_tables for R Generators = R single draws (random_scenario / envelope_scenario)."""
    single = random_scenario if name == "random" else envelope_scenario
    table = draw_tables(name, [np.random.default_rng(s) for s in range(20)], 4, 1.5)
    for seed, row in enumerate(table):
        expected = single(np.random.default_rng(seed), 4, 1.5)
        assert tables.scenario_of(row, GENERATED_CAPS, name, DESCRIPTIONS[name]) == expected


@pytest.mark.parametrize("name", GENERATORS)
def test_a_batch_set_from_a_table_equals_one_set_from_the_scenario_objects(name):
    """set_table (the reset fast path, objects built on demand) and set (Scenario objects)
    give the same arrays, hence the same reference and schedules at every time."""
    n = 32
    table = draw_tables(name, [np.random.default_rng(100 + i) for i in range(n)], 4, 2.0)
    from_table = ScenarioBatch([SCENARIOS["paper-application"]] * n)
    from_table.set_table(np.arange(n), table, GENERATED_CAPS, name, DESCRIPTIONS[name])
    objects = list(from_table.scenarios)
    assert all(s.name == name for s in objects)
    from_objects = ScenarioBatch(objects)
    t = np.linspace(0.0, 2.0, 4001)[None, :].repeat(n, axis=0)
    assert np.array_equal(from_table.reference(t), from_objects.reference(t))
    for got, expected in zip(
        from_table.schedules_rows(np.arange(n), t), from_objects.schedules_rows(np.arange(n), t),
        strict=True,
    ):  # fmt: skip
        assert np.array_equal(got, expected)
    assert np.array_equal(from_table.duration, from_objects.duration)
    assert np.array_equal(from_table.initial_level, from_objects.initial_level)


def test_a_partial_set_table_keeps_the_other_rows():
    n = 6
    batch = ScenarioBatch([SCENARIOS["paper-application"]] * n)
    table = draw_tables("random", [np.random.default_rng(7), np.random.default_rng(8)], 4, 2.0)
    batch.set_table(np.array([1, 4]), table, GENERATED_CAPS, "random", DESCRIPTIONS["random"])
    assert batch.scenario_of(0) == SCENARIOS["paper-application"]
    assert batch.scenario_of(1) == random_scenario(np.random.default_rng(7), 4, 2.0)
    assert batch.scenario_of(4) == random_scenario(np.random.default_rng(8), 4, 2.0)
    t = np.full((n, 1), 3.7)
    expected = ScenarioBatch([batch.scenario_of(i) for i in range(n)]).reference(t)
    assert np.array_equal(batch.reference(t), expected)


def test_the_task_draws_the_generator_s_scenario_of_each_row_seed():
    """A task on a generator: row i's scenario is the generator's draw from rngs[i] alone."""
    task = Task(TaskConfig(scenario="random-envelope", random_duration=1.0), num_envs=3)
    task.reset([np.random.default_rng(s) for s in (5, 6, 7)])
    for row, seed in enumerate((5, 6, 7)):
        assert task.scenario_of(row) == envelope_scenario(np.random.default_rng(seed), 4, 1.0)
