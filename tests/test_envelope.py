"""The operating envelope (docs/envelope.md): its generator covers every family, its training
envs mix the sensor settings, and the three suites (training, validation, test) share no seed
and no case."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import train
from agents.evaluation import suites
from agents.evaluation.cases import resolve_scenario
from agents.residual import ResidualConfig
from agents.residual.run import VALIDATION_SEED
from agents.residual.vec_env import MixedVecEnv, training_vec_env
from dvsa_gym.params import ENVELOPE_SENSOR_PRESETS, nonidealities_preset
from dvsa_gym.scenarios import SCENARIOS, ScenarioBatch, envelope_scenario, load_scenario
from dvsa_gym.scenarios.generator import envelope_amplitude_limit

NUM_LEVELS = 4
TRAINING_SEEDS = range(5)
"""The five seeds of benchmarks/seeds.py; training row i of seed s is seeded with s + i."""


def _sample(count: int = 200):
    rng = np.random.default_rng(14)
    return [envelope_scenario(rng, NUM_LEVELS, 2.0) for _ in range(count)]


def test_envelope_sample_contains_every_family_of_the_envelope():
    kinds, signs, levels, sides = set(), set(), set(), set()
    contact = loaded_switch = high_sine = high_chirp = False
    for scenario in _sample():
        scenario.validate_levels(NUM_LEVELS)
        levels.add(scenario.initial_level)
        levels |= {request.level for request in scenario.stiffness}
        for segment in scenario.reference:
            kinds.add(segment.kind)
            if segment.kind == "step":
                signs.add(np.sign(segment.value))
            if segment.kind == "sine" and segment.frequency >= 50.0:
                high_sine = True
            if segment.kind == "chirp" and max(segment.f0, segment.f1) >= 50.0:
                high_chirp = True
        contact |= scenario.initial_contact or bool(scenario.contact)
        sides |= {d.side for d in scenario.disturbances}
        for request in scenario.stiffness:  # requested while the reference asks for torque
            loaded_switch |= abs(_reference(scenario, np.array([request.t]))[0]) > 0.5
    assert kinds == {"step", "ramp", "sine", "chirp"}
    assert signs == {-1.0, 1.0}
    assert levels == set(range(NUM_LEVELS))
    assert contact and sides == {"motor", "load"}
    assert high_sine and high_chirp and loaded_switch


def _reference(scenario, t: np.ndarray) -> np.ndarray:
    """r(t) of one scenario at the times ``t`` (Eq. S5, through ScenarioBatch)."""
    return ScenarioBatch([scenario]).reference(t[None, :])[0]


def test_envelope_references_stay_within_the_torque_bound_and_eq_s8():
    for scenario in _sample(100):
        t = np.linspace(0.0, scenario.duration, 4001)
        r = _reference(scenario, t)
        assert np.abs(r).max() <= 5.0 + 1e-9
        for segment in scenario.reference:
            if segment.kind in ("sine", "chirp"):
                f = segment.frequency if segment.kind == "sine" else max(segment.f0, segment.f1)
                assert segment.amplitude <= envelope_amplitude_limit(f, segment.offset) + 1e-12


def test_envelope_generator_is_seeded_and_a_generator_not_a_scenario():
    first = envelope_scenario(np.random.default_rng(3))
    assert envelope_scenario(np.random.default_rng(3)) == first
    with pytest.raises(ValueError, match="envelope_scenario"):
        load_scenario("random-envelope")
    with pytest.raises(TypeError, match="Generator"):
        envelope_scenario(np.random.RandomState(0))


def test_envelope_training_envs_cover_ideal_and_realistic_sensors():
    config = ResidualConfig(scenario="random-envelope", nonidealities="envelope")
    env = training_vec_env(config, 8, seed=0)
    assert isinstance(env, MixedVecEnv) and env.num_envs == 8
    presets = [block.engine.config.nonidealities for block in env.blocks]
    assert presets == list(ENVELOPE_SENSOR_PRESETS)
    sensors = [block.engine.task.nonidealities for block in env.blocks]
    assert any(s.deflection_noise_std == 0 and not s.actuation_delay for s in sensors)
    assert any(s == nonidealities_preset("envelope") for s in sensors)
    assert all(s.param_randomization == pytest.approx(0.4) for s in sensors)
    obs = env.reset()
    assert obs.shape == (8, env.observation_space.shape[0])
    obs, reward, done, infos = env.step(np.zeros((8, 1)))
    assert obs.shape[0] == reward.shape[0] == done.shape[0] == len(infos) == 8
    assert isinstance(training_vec_env(ResidualConfig(), 3, seed=0), type(env.blocks[0]))


def _case_keys(cases):
    """What makes a case the same case: its scenario, plant and non-idealities."""
    return {(repr(resolve_scenario(c).to_dict()), c.plant, repr(c.nonidealities)) for c in cases}


@pytest.mark.parametrize("validation_suite", ["validation", "validation-envelope"])
def test_training_validation_and_test_suites_share_no_seed_and_no_case(validation_suite):
    test, validation = suites.suite("test"), suites.suite(validation_suite)
    test_seeds = {s for case in test for s in case.seeds}
    validation_seeds = {s for case in validation for s in case.seeds}
    n_envs, episodes = train.DEFAULTS["n_envs"], train.DEFAULTS["validation_episodes"]
    training_seeds = {s + i for s in TRAINING_SEEDS for i in range(n_envs)}
    validation_episode_seeds = {VALIDATION_SEED + i for i in range(episodes)}
    assert not test_seeds & validation_seeds
    assert not test_seeds & training_seeds and not test_seeds & validation_episode_seeds
    assert not validation_seeds & training_seeds
    assert not test_seeds & {s for case in suites.suite("benchmark") for s in case.seeds}
    assert not _case_keys(test) & _case_keys(validation)
    names = {case.scenario_name for case in test}
    assert all(name.startswith("test-") for name in names)
    assert not names & set(SCENARIOS)  # sealed: not reachable by name from the env


def test_the_envelope_validation_suite_is_disjoint_from_the_benchmark_validation_suite():
    envelope, benchmark = suites.suite("validation-envelope"), suites.suite("validation")
    assert not {s for c in envelope for s in c.seeds} & {s for c in benchmark for s in c.seeds}
    assert not _case_keys(envelope) & _case_keys(benchmark)
    names = {case.scenario_name for case in envelope}
    assert all(name.startswith("val-") for name in names) and not names & set(SCENARIOS)


def test_the_envelope_validation_suite_covers_the_test_families_within_the_envelope():
    envelope = suites.suite("validation-envelope")
    assert list(dict.fromkeys(c.family for c in envelope)) == list(suites.TEST_FAMILIES)
    mismatched = [c for c in envelope if c.plant != suites.NOMINAL]
    assert {c.family for c in mismatched} == {"mismatch-40"}
    factors = {  # each of J_m, J_l, B_m, B_l at x0.6 and x1.4, one at a time
        (f, round(getattr(c.plant, f) / getattr(suites.NOMINAL, f), 3))
        for c in mismatched
        for f in suites.MISMATCH_FIELDS.values()
        if getattr(c.plant, f) != getattr(suites.NOMINAL, f)
    }
    assert factors == {(f, x) for f in suites.MISMATCH_FIELDS.values() for x in (0.6, 1.4)}
    assert {"ideal", "realistic", *ENVELOPE_SENSOR_PRESETS} <= {
        c.nonidealities_label for c in envelope
    }
    for case in envelope:
        scenario = resolve_scenario(case)
        times = np.linspace(0.0, scenario.duration, 2001)
        assert np.max(np.abs(_reference(scenario, times))) <= 5.0 + 1e-9, case.name
        for segment in scenario.reference:
            if segment.kind in ("sine", "chirp"):
                top = max(segment.f0, segment.f1) if segment.kind == "chirp" else segment.frequency
                limit = envelope_amplitude_limit(top, segment.offset)
                assert segment.amplitude <= limit + 1e-12, case.name


def test_the_envelope_validation_suite_has_every_level_in_step_reversal_ramp_and_sine():
    # selection must see every stiffness level of the families whose cost depends most on the
    # level (docs/envelope.md, "The suites": a ramp at level 3 lost where levels 0 and 2 won)
    envelope = suites.suite("validation-envelope")
    for family in ("step", "step-reversal", "ramp", "sine"):
        levels = {resolve_scenario(c).initial_level for c in envelope if c.family == family}
        assert levels == {0, 1, 2, 3}, family


def test_the_level_probe_draws_every_level_of_both_kinds_on_seeds_no_suite_uses():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "level_probe.py"
    spec = importlib.util.spec_from_file_location("level_probe", path)
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    cases = probe.probe_cases(4242)
    kinds_levels = {(c.family, resolve_scenario(c).initial_level) for c in cases}
    assert kinds_levels == {(k, level) for k in probe.KINDS for level in range(NUM_LEVELS)}
    used = {s for name in suites.suite_names() for c in suites.suite(name) for s in c.seeds}
    assert not used & set(probe.NOISE_SEEDS)
    assert [c.scenario for c in probe.probe_cases(4242)] == [c.scenario for c in cases]
    assert [c.scenario for c in probe.probe_cases(4343)] != [c.scenario for c in cases]


def test_test_suite_has_every_envelope_family_with_ideal_and_realistic_sensors():
    test = suites.suite("test")
    assert [f for f in dict.fromkeys(c.family for c in test)] == list(suites.TEST_FAMILIES)
    labels = {c.nonidealities_label for c in test}
    assert {"ideal", "realistic"} <= labels
    factors = {
        round(getattr(c.plant, f) / getattr(suites.NOMINAL, f), 3)
        for c in test
        for f in suites.MISMATCH_FIELDS.values()
    }
    assert {0.6, 1.4} <= factors
    frequencies = [
        max(s.f0, s.f1) if s.kind == "chirp" else s.frequency
        for c in test
        for s in resolve_scenario(c).reference
        if s.kind in ("sine", "chirp")
    ]
    assert max(frequencies) >= 50.0


def test_a_stored_validation_reference_must_be_for_the_suite_selection_scores_on(tmp_path):
    import json

    from agents.residual.validation import FamilyScores, classical_scores

    families = {c.family for c in suites.suite("validation")}
    scores = FamilyScores({f: 0.01 for f in families}, {f: 1 for f in families}, 0, 0)
    path = tmp_path / "validation_reference.json"
    path.write_text(json.dumps({"arc": scores.__dict__}), encoding="utf-8")
    config = ResidualConfig(base="arc")
    assert classical_scores(config, ["arc"], str(path))["arc"] == scores
    with pytest.raises(ValueError, match="other families"):
        classical_scores(config, ["arc"], str(path), suites.suite("validation-envelope"))


def test_train_py_selects_on_the_suite_it_is_told_and_refuses_the_test_suite():
    assert train.parse_args([])["validation_suite"] == "validation-envelope"
    options = train.parse_args(["--validation-suite", "validation"])
    assert options["validation_suite"] == "validation"
    with pytest.raises(SystemExit):
        train.parse_args(["--validation-suite", "test"])


def test_train_py_seed_is_one_seed_here_not_an_abbreviation_of_the_ray_seeds_flag():
    ray, rest = train.RAY_FLAGS.parse_known_args(["--seed", "3", "--timesteps", "64"])
    assert ray.seeds is None and rest == ["--seed", "3", "--timesteps", "64"]
    assert train.parse_args(["--seed", "3"])["seed"] == 3
