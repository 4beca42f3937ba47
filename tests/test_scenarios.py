"""Scenarios as data: docs/scenarios.md, Eqs. (S1)-(S7), the JSON format and the registry.

Evaluation is compared against a scalar, per-row implementation written here from the equations
(``expected_reference`` and friends), not against the module's own compiled form.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from dvsa_gym import scenarios as sc
from dvsa_gym.params import DVSAParams
from dvsa_gym.scenarios import (
    SCENARIO_NAMES,
    SCENARIOS,
    ContactEvent,
    Disturbance,
    ReferenceSegment,
    Scenario,
    ScenarioBatch,
    ScenarioError,
    StiffnessRequest,
    load_scenario,
    random_scenario,
    save_scenario,
    scenario_names,
)

DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"
NUM_LEVELS = 4


# ------------------------------------------------------------- independent scalar reference
def segment_value(segment: ReferenceSegment, start: float, t: float) -> float:
    """Eqs. (S1)-(S4) at one time, straight from docs/scenarios.md."""
    tau = t - segment.t
    if segment.kind == "step":
        return segment.value
    if segment.kind == "ramp":
        return start + (segment.to - start) * min(max(tau / segment.duration, 0.0), 1.0)
    if segment.kind == "sine":
        return segment.offset + segment.amplitude * math.sin(
            2 * math.pi * segment.frequency * tau + segment.phase
        )
    D = segment.duration
    if tau >= D:
        return segment.offset
    sweep = segment.f0 * tau + (segment.f1 - segment.f0) * tau**2 / (2 * D)
    return segment.offset + segment.amplitude * math.sin(2 * math.pi * sweep)


def expected_reference(scenario: Scenario, t: float) -> float:
    """r(t): the last segment with t_0 <= t, 0 before the first; ramps without ``start``
    continue from the previous segment's value at their t_0."""
    active = None  # (segment, resolved ramp start)
    for segment in scenario.reference:
        if segment.t > t:
            break
        start = segment.start
        if segment.kind == "ramp" and start is None:
            start = 0.0 if active is None else segment_value(*active, segment.t)
        active = (segment, start)
    return 0.0 if active is None else segment_value(*active, t)


def expected_level(scenario: Scenario, t: float) -> int:
    levels = [r.level for r in scenario.stiffness if r.t <= t]
    return levels[-1] if levels else scenario.initial_level


def expected_contact(scenario: Scenario, t: float) -> bool:
    states = [e.on for e in scenario.contact if e.t <= t]
    return states[-1] if states else scenario.initial_contact


def expected_disturbance(scenario: Scenario, t: float) -> tuple[float, float]:
    total = {"motor": 0.0, "load": 0.0}
    for d in scenario.disturbances:
        if d.t <= t < d.t + d.duration:
            tau = t - d.t
            if d.kind == "step":
                total[d.side] += d.value
            else:
                total[d.side] += d.amplitude * math.sin(2 * math.pi * d.frequency * tau + d.phase)
    return total["motor"], total["load"]


def evaluate_one(scenario: Scenario, t) -> np.ndarray:
    """The batch's reference for a single scenario at times ``t`` (k,)."""
    return ScenarioBatch([scenario]).reference(np.asarray(t, dtype=float)[None])[0]


# ------------------------------------------------------------------------ registered scenarios
def test_paper_application_matches_fig8_timeline():
    scenario = load_scenario("paper-application")
    times = [-0.1, 0.0, 2.0, 3.999, 4.0, 4.25, 4.5, 4.75, 5.0, 6.0, 6.8, 6.999, 7.0, 9.999]
    expected = [0.0, 4.0, 4.0, 4.0, 4.0, 3.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 5.0, 5.0]
    np.testing.assert_allclose(evaluate_one(scenario, times), expected, atol=1e-12)
    assert scenario.duration == 10.0
    assert scenario.initial_level == 0
    batch = ScenarioBatch([scenario] * 4)
    t = np.array([0.0, 6.799, 6.8, 9.0])
    np.testing.assert_array_equal(batch.requested_level(t), [0, 0, 3, 3])
    assert not batch.contact(t).any()
    d_m, d_l = batch.disturbance(t)
    assert not d_m.any() and not d_l.any()


@pytest.mark.parametrize("level", range(NUM_LEVELS))
def test_step_scenario_is_a_unit_step_at_its_level(level):
    scenario = load_scenario(f"step-{level}")
    assert scenario.duration == 1.0
    assert scenario.initial_level == level
    assert scenario.stiffness == () and scenario.disturbances == ()
    assert not scenario.initial_contact
    np.testing.assert_array_equal(evaluate_one(scenario, [-1e-9, 0.0, 0.5, 1.0]), [0, 1, 1, 1])
    batch = ScenarioBatch([scenario])
    assert batch.requested_level(np.array([0.7]))[0] == level


@pytest.mark.parametrize(
    "base", [f"step-{level}" for level in range(NUM_LEVELS)] + ["paper-application"]
)
def test_disturbance_variant_adds_a_load_step_and_a_motor_ripple(base):
    plain, disturbed = load_scenario(base), load_scenario(f"{base}-disturbance")
    assert disturbed.reference == plain.reference
    assert disturbed.stiffness == plain.stiffness
    onset = 0.5 if base.startswith("step") else 2.0
    batch = ScenarioBatch([disturbed, plain])
    for t in (0.0, 0.03, onset - 0.01, onset, plain.duration - 0.01):
        d_m, d_l = batch.disturbance(np.array([t, t]))
        assert d_m[0] == pytest.approx(0.005 * math.sin(2 * math.pi * 5.0 * t), abs=1e-12)
        assert d_l[0] == (0.2 if t >= onset else 0.0)
        assert d_m[1] == 0.0 and d_l[1] == 0.0
    # Moderate: at the joint, at most 5 % of what the motor can apply (N tau_max = 10 Nm).
    params = DVSAParams()
    authority = params.gear_ratio * params.motor_torque_limit
    for d in disturbed.disturbances:
        at_joint = (abs(d.value) + abs(d.amplitude)) * (
            params.gear_ratio if d.side == "motor" else 1
        )
        assert at_joint <= 0.05 * authority


@pytest.mark.parametrize(
    "base", [f"step-{level}" for level in range(NUM_LEVELS)] + ["paper-application"]
)
def test_contact_variant_is_in_contact_throughout(base):
    plain, touching = load_scenario(base), load_scenario(f"{base}-contact")
    assert touching.replace(name=plain.name, initial_contact=False, description="") == (
        plain.replace(description="")
    )
    batch = ScenarioBatch([touching])
    for t in np.linspace(0.0, touching.duration, 7):
        assert batch.contact(np.array([t]))[0]


def test_scenario_names_list_every_registered_scenario_and_the_generator():
    names = scenario_names()
    assert names == list(SCENARIO_NAMES)
    assert names[-1] == "random"
    assert set(names[:-1]) == set(SCENARIOS)
    assert len(SCENARIOS) == 15
    for name in SCENARIOS:
        assert load_scenario(name).name == name
        SCENARIOS[name].validate_levels(NUM_LEVELS)


def test_load_random_points_to_the_generator():
    with pytest.raises(ValueError, match="random_scenario"):
        load_scenario("random")


def test_unknown_scenario_error_lists_choices():
    with pytest.raises(ValueError) as error:
        load_scenario("step-9")
    message = str(error.value)
    assert "'step-9'" in message
    for name in SCENARIO_NAMES:
        assert name in message


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.json"):
        load_scenario(tmp_path / "nothing.json")


# ------------------------------------------------------------------------ reference equations
@pytest.mark.parametrize("start", [None, -1.0])
def test_ramp_interpolates_linearly(start):
    scenario = Scenario(
        "ramp",
        3.0,
        (ReferenceSegment.step(0.0, 2.0), ReferenceSegment.ramp(1.0, 6.0, 0.5, start=start)),
    )
    begin = 2.0 if start is None else start
    t = np.linspace(1.0, 1.5, 11)
    np.testing.assert_allclose(evaluate_one(scenario, t), begin + (6.0 - begin) * (t - 1.0) / 0.5)
    np.testing.assert_allclose(evaluate_one(scenario, [1.5, 2.0, 3.0]), 6.0)


def test_ramp_without_start_continues_from_where_the_reference_is():
    sine = ReferenceSegment.sine(0.0, amplitude=1.5, frequency=0.7, offset=0.5, phase=0.3)
    scenario = Scenario("sine-ramp", 2.0, (sine, ReferenceSegment.ramp(1.2, 0.0, 0.4)))
    at_switch = 0.5 + 1.5 * math.sin(2 * math.pi * 0.7 * 1.2 + 0.3)
    left, right = evaluate_one(scenario, [1.2 - 1e-12, 1.2])
    assert right == pytest.approx(at_switch, abs=1e-12)
    assert left == pytest.approx(right, abs=1e-9)  # no jump


def test_first_ramp_without_start_starts_at_zero():
    scenario = Scenario("ramp-first", 1.0, (ReferenceSegment.ramp(0.2, 1.0, 0.4),))
    np.testing.assert_allclose(evaluate_one(scenario, [0.0, 0.2, 0.4, 0.6]), [0, 0, 0.5, 1])


def test_sine_matches_closed_form():
    sine = ReferenceSegment.sine(0.5, amplitude=2.0, frequency=3.0, offset=-1.0, phase=1.0)
    t = np.linspace(0.5, 1.5, 101)
    np.testing.assert_allclose(
        evaluate_one(Scenario("sine", 2.0, (sine,)), t),
        -1.0 + 2.0 * np.sin(2 * np.pi * 3.0 * (t - 0.5) + 1.0),
        atol=1e-12,
    )


def test_chirp_frequency_sweeps_linearly_from_f0_to_f1_then_holds_offset():
    f0, f1, D, t0 = 2.0, 20.0, 2.0, 0.5
    chirp = ReferenceSegment.chirp(t0, amplitude=1.0, f0=f0, f1=f1, duration=D, offset=0.25)
    scenario = Scenario("chirp", 3.0, (chirp,))
    t = np.linspace(t0, t0 + D, 400_001)[:-1]
    wave = evaluate_one(scenario, t) - 0.25
    crossings = t[1:][np.diff(np.sign(wave)) != 0]
    # Two zero crossings per cycle; cycles = integral of f0 + (f1 - f0) tau / D = D (f0 + f1) / 2.
    assert abs(len(crossings) - D * (f0 + f1)) <= 1
    # Local frequency from the spacing of crossings: 1 / (2 spacing) = f0 + (f1 - f0) tau / D.
    spacing = np.diff(crossings)
    middle = 0.5 * (crossings[1:] + crossings[:-1]) - t0
    np.testing.assert_allclose(1.0 / (2.0 * spacing), f0 + (f1 - f0) * middle / D, rtol=0.01)
    np.testing.assert_allclose(evaluate_one(scenario, [t0 + D, t0 + D + 0.3, 3.0]), 0.25)


def test_empty_reference_is_zero():
    scenario = Scenario("nothing", 1.0, ())
    np.testing.assert_array_equal(evaluate_one(scenario, [0.0, 0.5, 1.0]), 0.0)


# ---------------------------------------------------------------------- batch evaluation
def test_batch_evaluation_matches_per_row():
    rng = np.random.default_rng(7)
    scenarios = [random_scenario(rng) for _ in range(64)] + [SCENARIOS["paper-application"]]
    batch = ScenarioBatch(scenarios)
    n = len(scenarios)
    chunk = rng.uniform(-0.1, 2.0, n)[:, None] + 0.0002 * np.arange(300)  # like the env's chunks
    scattered = rng.uniform(-0.2, 2.2, (n, 40))  # arbitrary, unsorted times
    for t in (chunk, scattered):
        r = batch.reference(t)
        assert r.shape == t.shape
        for i in range(n):
            for j in range(0, t.shape[1], 13):
                assert r[i, j] == pytest.approx(expected_reference(scenarios[i], t[i, j]), abs=1e-9)
    for t in rng.uniform(0.0, 2.0, (20, n)):
        r = batch.reference(t)
        level = batch.requested_level(t)
        contact = batch.contact(t)
        d_m, d_l = batch.disturbance(t)
        assert level.dtype.kind == "i" and contact.dtype == bool
        for i, scenario in enumerate(scenarios):
            assert r[i] == pytest.approx(expected_reference(scenario, t[i]), abs=1e-9)
            assert level[i] == expected_level(scenario, t[i])
            assert contact[i] == expected_contact(scenario, t[i])
            expected_m, expected_l = expected_disturbance(scenario, t[i])
            assert d_m[i] == pytest.approx(expected_m, abs=1e-12)
            assert d_l[i] == pytest.approx(expected_l, abs=1e-12)


def test_requested_level_and_contact_schedules():
    scheduled = Scenario(
        "schedules",
        2.0,
        (ReferenceSegment.step(0.0, 1.0),),
        stiffness=(StiffnessRequest(0.5, 2), StiffnessRequest(1.0, 1)),
        initial_level=3,
        contact=(ContactEvent(0.25, True), ContactEvent(1.5, False)),
    )
    plain = Scenario("plain", 2.0, (), initial_level=1, initial_contact=True)
    batch = ScenarioBatch([scheduled, plain])
    cases = [(0.0, 3, False), (0.25, 3, True), (0.5, 2, True), (0.999, 2, True), (1.0, 1, True)]
    cases += [(1.5, 1, False), (2.0, 1, False)]
    for t, level, contact in cases:
        times = np.array([t, t])
        np.testing.assert_array_equal(batch.requested_level(times), [level, 1])
        np.testing.assert_array_equal(batch.contact(times), [contact, True])


def test_disturbance_is_active_on_a_half_open_interval_and_sums_per_side():
    scenario = Scenario(
        "disturbed",
        2.0,
        (),
        disturbances=(
            Disturbance.step("load", 0.5, 0.2, duration=0.5),
            Disturbance.step("load", 0.7, -0.05),
            Disturbance.sine("motor", 0.2, amplitude=0.01, frequency=2.0, phase=0.5),
        ),
    )
    batch = ScenarioBatch([scenario])
    for t, load in [(0.49, 0.0), (0.5, 0.2), (0.7, 0.15), (0.999, 0.15), (1.0, -0.05)]:
        d_m, d_l = batch.disturbance(np.array([t]))
        assert d_l[0] == pytest.approx(load, abs=1e-15)
        assert d_m[0] == pytest.approx(0.01 * math.sin(2 * math.pi * 2.0 * (t - 0.2) + 0.5))
    assert batch.disturbance(np.array([0.1]))[0][0] == 0.0


def test_set_rows_replaces_only_those_rows():
    rng = np.random.default_rng(3)
    old = [SCENARIOS["step-0"], SCENARIOS["paper-application"], SCENARIOS["step-2-disturbance"]]
    batch = ScenarioBatch(old)
    t = np.array([0.3, 4.5, 0.7])
    chunk = t[:, None] + 0.001 * np.arange(50)
    before = (batch.reference(chunk), batch.requested_level(t), batch.disturbance(t))
    # A new scenario with more segments, requests, events and disturbances forces a reallocation.
    new = max((random_scenario(rng) for _ in range(50)), key=lambda s: len(s.reference))
    new = new.replace(
        stiffness=(StiffnessRequest(0.1, 1), StiffnessRequest(0.2, 2), StiffnessRequest(0.3, 0)),
        disturbances=tuple(Disturbance.step("motor", 0.1 * i, 0.001) for i in range(4)),
    )
    batch.set(np.array([1]), [new])
    assert batch.scenarios == (old[0], new, old[2])
    assert batch.duration.tolist() == [1.0, new.duration, 1.0]
    after = (batch.reference(chunk), batch.requested_level(t), batch.disturbance(t))
    fresh = ScenarioBatch([new])
    for kept in (0, 2):
        np.testing.assert_array_equal(after[0][kept], before[0][kept])
        assert after[1][kept] == before[1][kept]
        assert after[2][0][kept] == before[2][0][kept] and after[2][1][kept] == before[2][1][kept]
    np.testing.assert_array_equal(after[0][1], fresh.reference(chunk[1:2])[0])
    assert after[1][1] == fresh.requested_level(t[1:2])[0]
    assert after[2][0][1] == fresh.disturbance(t[1:2])[0][0]
    # A boolean mask works too, and a smaller scenario leaves no stale pieces behind.
    batch.set(np.array([False, True, False]), [old[0]])
    np.testing.assert_array_equal(
        batch.reference(chunk), before[0] * [[1], [0], [1]] + [[0], [1], [0]]
    )


def test_batch_refuses_times_of_the_wrong_shape():
    batch = ScenarioBatch([SCENARIOS["step-0"]] * 3)
    with pytest.raises(ValueError, match=r"\(N,\) or \(N, k\) with N = 3"):
        batch.reference(np.zeros(4))
    with pytest.raises(ValueError, match=r"\(N,\) with N = 3"):
        batch.requested_level(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="one scenario per row"):
        batch.set([0, 1], [SCENARIOS["step-1"]])
    with pytest.raises(ValueError, match=r"rows must be in \[0, 2\]"):
        batch.set([3], [SCENARIOS["step-1"]])


# ----------------------------------------------------------------------------------- JSON
def test_json_roundtrip(tmp_path):
    rng = np.random.default_rng(11)
    for scenario in [*SCENARIOS.values(), *(random_scenario(rng) for _ in range(30))]:
        text = json.dumps(scenario.to_dict(), allow_nan=False)
        assert Scenario.from_dict(json.loads(text)) == scenario
        path = tmp_path / f"{scenario.name}.json"
        save_scenario(scenario, path)
        assert load_scenario(path) == scenario


def test_save_scenario_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "scenario.json"
    save_scenario(SCENARIOS["step-0"], path)
    save_scenario(SCENARIOS["step-1"], path)  # overwrites
    assert load_scenario(path) == SCENARIOS["step-1"]
    assert os.listdir(tmp_path) == ["scenario.json"]  # no temporary file left behind

    def fail(*args):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        save_scenario(SCENARIOS["step-2"], path)
    assert load_scenario(path) == SCENARIOS["step-1"]  # the old file is intact
    assert os.listdir(tmp_path) == ["scenario.json"]


def test_docs_example_file_loads(tmp_path):
    block = re.search(r"```json\n(.*?)```", DOCS.read_text(encoding="utf-8"), re.S).group(1)
    path = tmp_path / "example.json"
    path.write_text(block, encoding="utf-8")
    scenario = load_scenario(path)
    scenario.validate_levels(NUM_LEVELS)
    assert [s.kind for s in scenario.reference] == ["step", "ramp", "sine", "chirp"]
    np.testing.assert_allclose(evaluate_one(scenario, [0.0, 0.625, 0.75, 1.0]), [2, 1, 0, 1])


VALID = {
    "name": "x",
    "duration": 2.0,
    "reference": [
        {"kind": "step", "t": 0.0, "value": 1.0},
        {"kind": "ramp", "t": 1.0, "to": 0.0, "duration": 0.5},
    ],
}


def edited(change) -> str:
    """The JSON text of VALID after ``change(d)`` mutated a copy ``d`` of it."""
    d = json.loads(json.dumps(VALID))
    change(d)
    return json.dumps(d)


def second_segment(**fields):
    return lambda d: d["reference"][1].update(fields)


MALFORMED = [
    ('{"name": "x", "duration": 2.0,', "is not valid JSON"),
    ("[1, 2]", "scenario must be a JSON object"),
    (edited(lambda d: d.pop("duration")), "duration is required"),
    (edited(lambda d: d.update(duration="2 s")), "duration must be a number, got '2 s'"),
    (edited(lambda d: d.update(duration=-1)), "duration must be > 0, got -1.0"),
    (edited(lambda d: d.pop("reference")), "reference is required"),
    (edited(lambda d: d.update(reference={"kind": "step"})), "reference must be a list"),
    (edited(second_segment(kind="jump")), "reference[1].kind must be one of"),
    (edited(second_segment(duration=-1)), "reference[1].duration must be > 0, got -1.0"),
    (edited(lambda d: d["reference"][1].pop("to")), "reference[1].to is required"),
    (edited(second_segment(frequency=3.0)), "reference[1].frequency is not a known field"),
    (edited(second_segment(t=0.0)), "reference[1].t must be > reference[0].t = 0.0"),
    (edited(second_segment(t=5.0)), "reference[1].t must be <= duration = 2.0"),
    (edited(lambda d: d["reference"].__setitem__(0, 3)), "reference[0] must be a JSON object"),
    (
        edited(lambda d: d.update(initial_level=1.5)),
        "initial_level must be an integer, got 1.5",
    ),
    (
        edited(lambda d: d.update(initial_contact="yes")),
        "initial_contact must be true or false",
    ),
    (
        edited(lambda d: d.update(stiffness=[{"t": 0.5, "level": -1}])),
        "stiffness[0].level must be >= 0",
    ),
    (edited(lambda d: d.update(contact=[{"t": 0.5}])), "contact[0].on is required"),
    (
        edited(
            lambda d: d.update(disturbances=[{"side": "joint", "kind": "step", "t": 0, "value": 1}])
        ),
        "disturbances[0].side must be one of ['load', 'motor'], got 'joint'",
    ),
    (
        edited(
            lambda d: d.update(
                disturbances=[{"side": "load", "kind": "sine", "t": 0, "amplitude": 1}]
            )
        ),
        "disturbances[0].frequency is required",
    ),
    (edited(lambda d: d.update(colour="red")), "colour is not a known field"),
]
"""(file content, what the error must say): each breaks one field of VALID."""


@pytest.mark.parametrize(("content", "expected"), MALFORMED, ids=[e for _, e in MALFORMED])
def test_malformed_file_names_file_and_field(tmp_path, content, expected):
    path = tmp_path / "bad.json"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(ValueError) as error:
        load_scenario(path)
    assert str(path) in str(error.value)
    assert expected in str(error.value)


def test_objects_built_in_python_are_validated():
    with pytest.raises(ScenarioError, match=r"ReferenceSegment.duration must be > 0, got -1.0"):
        ReferenceSegment.ramp(0.0, to=1.0, duration=-1)
    with pytest.raises(
        ScenarioError, match="ReferenceSegment.frequency is not used by kind 'step'"
    ):
        ReferenceSegment("step", 0.0, value=1.0, frequency=2.0)
    with pytest.raises(ScenarioError, match="Disturbance.duration must be > 0"):
        Disturbance.step("load", 0.0, 0.1, duration=0.0)
    with pytest.raises(ScenarioError, match="StiffnessRequest.level must be an integer"):
        StiffnessRequest(0.0, True)
    with pytest.raises(ScenarioError, match=r"stiffness\[1\].t must be > stiffness\[0\].t"):
        Scenario("x", 1.0, (), stiffness=(StiffnessRequest(0.5, 1), StiffnessRequest(0.5, 2)))
    scenario = Scenario("x", 1.0, (), initial_level=1, stiffness=(StiffnessRequest(0.5, 4),))
    with pytest.raises(ValueError, match=r"stiffness\[0\].level must be in \[0, 3\].*got 4"):
        scenario.validate_levels(NUM_LEVELS)
    with pytest.raises(ValueError, match=r"initial_level must be in \[0, 0\]"):
        scenario.validate_levels(1)


# ------------------------------------------------------------------------------ generator
def test_random_scenario_is_seeded():
    np.random.seed(123)  # noqa: NPY002 (the legacy global state must stay untouched)
    global_state = np.random.get_state()[1].copy()  # noqa: NPY002
    first = random_scenario(np.random.default_rng(42))
    assert random_scenario(np.random.default_rng(42)) == first
    assert random_scenario(np.random.default_rng(43)) != first
    np.testing.assert_array_equal(np.random.get_state()[1], global_state)  # noqa: NPY002


def test_random_scenarios_are_valid():
    rng = np.random.default_rng(2024)
    kinds, disturbance_counts, toggles, request_counts = set(), set(), set(), set()
    for _ in range(200):
        scenario = random_scenario(rng, num_levels=NUM_LEVELS, duration=2.0)
        scenario.validate_levels(NUM_LEVELS)
        assert scenario.duration == 2.0
        assert 2 <= len(scenario.reference) <= 5 and scenario.reference[0].t == 0.0
        assert len(scenario.stiffness) <= 2
        for segment in scenario.reference:
            kinds.add(segment.kind)
            if segment.kind == "sine":
                assert 0.5 <= segment.frequency <= 10.0
            if segment.kind == "chirp":
                assert 0.5 <= segment.f0 <= 20.0 and 0.5 <= segment.f1 <= 20.0
        r = evaluate_one(scenario, np.linspace(0.0, 2.0, 2001))
        assert np.all(np.isfinite(r)) and np.abs(r).max() <= 5.0 + 1e-9
        for d in scenario.disturbances:
            assert abs(d.value) + abs(d.amplitude) <= (0.01 if d.side == "motor" else 0.3)
        disturbance_counts.add(len(scenario.disturbances))
        toggles.add(len(scenario.contact))
        request_counts.add(len(scenario.stiffness))
    assert kinds == {"step", "ramp", "sine", "chirp"}
    assert disturbance_counts == {0, 1, 2} and toggles == {0, 1} and request_counts == {0, 1, 2}


def test_random_scenario_respects_levels_and_duration():
    rng = np.random.default_rng(5)
    for _ in range(50):
        scenario = random_scenario(rng, num_levels=2, duration=0.3)
        scenario.validate_levels(2)
        assert scenario.duration == 0.3
    assert random_scenario(rng, num_levels=1).stiffness == ()
    with pytest.raises(TypeError, match="Generator"):
        random_scenario(np.random.RandomState(0))


def test_load_scenario_returns_a_scenario_object_as_it_is():
    scenario = sc.load_scenario("step-2")
    assert sc.load_scenario(scenario) is scenario


@pytest.mark.parametrize("first_column", [0, 300])
@pytest.mark.parametrize("subset", [False, True])
def test_window_refill_kernels_equal_the_batch_queries(first_column, subset):
    """reference_into / schedules_into (the compiled window refills) write exactly what
    reference_rows / schedules_rows return for the same rows and times."""
    n, width, dt = 48, 1100, 1e-4
    rngs = [np.random.default_rng(100 + i) for i in range(n)]
    batch = ScenarioBatch([random_scenario(rng, 4, 0.3) for rng in rngs])
    window_start = np.arange(n, dtype=np.int64) * 37  # rows at different steps of their episode
    rows = np.arange(0, n, 3) if subset else np.arange(n)
    reference = np.full((width, n), np.nan)
    schedules = (
        np.full((width - 76, n), np.nan),
        np.full((width - 76, n), np.nan),
        np.full((width - 76, n), -1, dtype=np.intp),
        np.zeros((width - 76, n), dtype=bool),
    )
    batch.reference_into(rows, first_column, window_start, dt, reference)
    batch.schedules_into(rows, first_column, window_start, dt, schedules)
    t = (window_start[rows, None] + np.arange(first_column, width)[None, :]) * dt
    assert np.array_equal(reference[first_column:, rows], batch.reference_rows(rows, t).T)
    expected = batch.schedules_rows(rows, t[:, : width - 76 - first_column])
    for written, value in zip(schedules, expected, strict=True):
        assert np.array_equal(written[first_column:, rows], value.T)
    assert np.isnan(reference[:first_column]).all()
