"""The evaluator: docs/metrics.md, Eqs. (E1)-(E11), the records and the evaluate.py CLI.

Metric functions are checked against closed-form results (first- and second-order step
responses, the integral of an exponential), not against the module's own output.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import evaluation as ev
from agents import policies as pol
from agents.classical.gains import GAINS_PATH
from agents.evaluation import suites
from dvsa_gym import files
from dvsa_gym.params import DVSAParams
from dvsa_gym.scenarios import ReferenceSegment, Scenario, ScenarioBatch, load_scenario

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("evaluate", ROOT / "evaluate.py")
evaluate = importlib.util.module_from_spec(_spec)  # the CLI script at the repository root
sys.modules.setdefault("evaluate", evaluate)
_spec.loader.exec_module(evaluate)

DT = 1e-4
NEEDS_GAINS = pytest.mark.skipif(
    not GAINS_PATH.exists(),
    reason=f"no designed gains at {GAINS_PATH} (python -m agents.classical.design)",
)


# ------------------------------------------------------------------ helpers
def episode_of(t, torque, torque_ref, level=None, motor=None, terminated=False) -> ev.Episode:
    n = t.size
    return ev.Episode(
        time=t,
        torque=np.asarray(torque, dtype=float),
        torque_ref=np.asarray(torque_ref, dtype=float),
        motor_torque=np.zeros(n, np.float32) if motor is None else np.asarray(motor, np.float32),
        stiffness_level=np.zeros(n, np.int8) if level is None else np.asarray(level, np.int8),
        switch_blocked=np.zeros(n, dtype=bool),
        terminated=terminated,
        unloads=None,
    )


def step_scenario(duration: float, value: float = 1.0, level: int = 1) -> Scenario:
    return Scenario(
        name="short-step",
        duration=duration,
        reference=(ReferenceSegment.step(0.0, value),),
        initial_level=level,
    )


class ConstantPolicy:
    """Commands a fixed normalized motor torque and keeps the current level (obs index 10)."""

    def __init__(self, motor: float) -> None:
        self.motor = motor

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        n = obs.shape[0]
        level = np.rint(obs[:, 10]).astype(np.int64)
        return {"motor": np.full((n, 1), self.motor, np.float32), "stiffness": level}, state


class ProportionalPolicy:
    """u = k (r - tau_measured) / tau_max: a tiny torque loop that needs no gains file."""

    def __init__(self, gain: float = 0.02) -> None:
        self.gain = gain

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        u = self.gain * (obs[:, 0] - obs[:, 5]) / 0.5
        level = np.rint(obs[:, 10]).astype(np.int64)
        return {"motor": u[:, None].astype(np.float32), "stiffness": level}, state


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    path = tmp_path / "short.json"
    path.write_text(json.dumps(step_scenario(0.05).to_dict()))
    return path


# ------------------------------------------------------------------ step metrics (E6)-(E9)
@pytest.mark.parametrize(("r_before", "r_after"), [(0.0, 1.0), (1.0, -1.0), (2.0, 4.5)])
def test_first_order_rise_and_settling_times_match_closed_form(r_before, r_after):
    # tau(t) = r_a + (r_b - r_a) exp(-t / T_c): y = 1 - exp(-t/T_c) reaches y at -T_c ln(1 - y).
    time_constant = 0.01
    t = np.arange(0.0, 0.2, DT)
    torque = r_after + (r_before - r_after) * np.exp(-t / time_constant)
    m = ev.step_response(t, torque, r_before, r_after)
    assert m["rise_time_s"] == pytest.approx(time_constant * math.log(9.0), rel=1e-5)
    assert m["settling_time_s"] == pytest.approx(time_constant * math.log(50.0), rel=1e-5)
    assert m["settled"] is True
    assert m["overshoot_pct"] == 0.0


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot_matches_closed_form(zeta):
    omega = 200.0
    t = np.arange(0.0, 0.5, 1e-5)
    wd = omega * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * omega * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)
    )
    m = ev.step_response(t, 2.0 * y, 0.0, 2.0)
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert m["overshoot_pct"] == pytest.approx(expected, rel=1e-4)


def test_settling_time_is_the_last_exit_from_the_band():
    t = np.arange(0.0, 1.0, DT)
    torque = np.ones_like(t)
    torque[t < 0.1] = 0.0
    torque[(t >= 0.5) & (t < 0.6)] = 1.05  # leaves the 2 % band again at 0.5 s
    m = ev.step_response(t, torque, 0.0, 1.0)
    assert m["settling_time_s"] == pytest.approx(0.6, abs=DT)
    assert m["overshoot_pct"] == pytest.approx(5.0)


def test_a_response_that_ends_outside_the_band_has_not_settled():
    t = np.arange(0.0, 0.1, DT)
    m = ev.step_response(t, np.full(t.size, 0.5), 0.0, 1.0)
    assert m["settled"] is False and m["settling_time_s"] is None
    assert m["rise_time_s"] is None  # never reaches 90 %


def test_steady_state_error_is_the_mean_over_the_last_tenth():
    torque = np.concatenate([np.zeros(90), np.full(10, 0.9)])
    assert ev.steady_state_error(torque, np.ones(100)) == pytest.approx(0.1)


# ------------------------------------------------------------------ episode metrics (E1)-(E5)
def test_iae_and_rmse_of_an_exponential_error_match_closed_form():
    # e(t) = exp(-t / T_c) on [0, D]: IAE = T_c (1 - e^(-D/T_c)), ISE = T_c/2 (1 - e^(-2D/T_c)).
    time_constant, duration = 0.05, 1.0
    t = np.arange(0.0, duration + DT / 2, DT)
    error = np.exp(-t / time_constant)
    m = ev.episode_metrics(episode_of(t, error, np.zeros_like(t)), step_scenario(duration), 0.5)
    iae = time_constant * (1 - math.exp(-duration / time_constant))
    ise = time_constant / 2 * (1 - math.exp(-2 * duration / time_constant))
    assert m["iae_nms"] == pytest.approx(iae, rel=1e-6)
    assert m["rmse_nm"] == pytest.approx(math.sqrt(ise / duration), rel=1e-6)
    assert m["max_abs_error_nm"] == pytest.approx(1.0)


def test_motor_torque_metrics_count_the_saturated_periods():
    t = np.arange(0.0, 0.01 + DT / 2, DT)  # 101 samples: u_0 at reset, then 100 periods
    motor = np.zeros(t.size)
    motor[1:26] = 0.5  # 25 periods at the limit
    motor[26:51] = -0.25
    m = ev.episode_metrics(
        episode_of(t, np.zeros_like(t), np.zeros_like(t), motor=motor), step_scenario(0.01), 0.5
    )
    assert m["saturated_fraction"] == pytest.approx(0.25)
    assert m["motor_torque_peak_nm"] == pytest.approx(0.5)
    assert m["motor_torque_rms_nm"] == pytest.approx(math.sqrt((25 * 0.25 + 25 * 0.0625) / 100))


# ------------------------------------------------------------------ segments (E10)
def test_paper_application_splits_at_steps_ramp_end_and_the_switch():
    scenario = load_scenario("paper-application")
    dt = 1e-3
    t = np.arange(0, round(scenario.duration / dt) + 1) * dt
    r = ScenarioBatch([scenario]).reference(t[None, :])[0]
    level = np.where(t >= 6.9 - 1e-9, 3, 0)
    segments = ev.split_segments(t, r, level, scenario)
    got = [(round(s["t_start"], 6), s["kind"], s["cause"], s["level"]) for s in segments]
    assert got == [
        (0.0, "step", "reference", 0),
        (4.0, "ramp", "reference", 0),
        (5.0, "hold", "reference", 0),
        (6.9, "hold", "switch", 3),
        (7.0, "step", "reference", 3),
    ]
    assert segments[0]["r_after"] - segments[0]["r_before"] == pytest.approx(4.0)
    assert segments[-1]["r_after"] - segments[-1]["r_before"] == pytest.approx(5.0)


def test_step_metrics_are_null_outside_step_segments():
    scenario = Scenario(
        name="step-then-sine",
        duration=0.2,
        reference=(ReferenceSegment.step(0.0, 1.0), ReferenceSegment.sine(0.1, 0.5, 20.0)),
    )
    t = np.arange(0, 2001) * DT
    r = ScenarioBatch([scenario]).reference(t[None, :])[0]
    m = ev.episode_metrics(episode_of(t, r, r), scenario, 0.5)  # perfect tracking
    step, sine = m["segments"]
    assert (step["kind"], sine["kind"]) == ("step", "sine")
    assert (step["rise_time_s"], step["settling_time_s"], step["overshoot_pct"]) == (0, 0, 0)
    assert step["steady_state_error"] == 0.0
    for key in ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error"):
        assert sine[key] is None
    assert set(step) == set(ev.SEGMENT_KEYS)
    assert m["step_segments"] == 1


# ------------------------------------------------------------------ rollout
def test_policies_in_one_env_meet_the_same_noise_and_seeds_reproduce():
    case = suites.EvalCase(
        "short", step_scenario(0.02), "custom", nonidealities="realistic", seeds=(3, 4)
    )
    policies = {"a": ProportionalPolicy(), "b": ProportionalPolicy()}
    first, _, _ = ev.evaluate(policies, [case], show_progress=False)
    again, _, _ = ev.evaluate({"a": ProportionalPolicy()}, [case], show_progress=False)
    by = {(r["policy"], r["seed"]): r["metrics"] for r in first}
    assert by[("a", 3)] == by[("b", 3)]  # common random numbers across policies
    assert by[("a", 3)] != by[("a", 4)]  # different seeds, different noise
    assert [r["metrics"] for r in again] == [by[("a", 3)], by[("a", 4)]]


def test_an_episode_is_scored_only_up_to_its_limit_violation():
    soft = DVSAParams().replace(level_stiffness_scale=(0.05, 1.0, 1.0, 1.0))
    case = suites.EvalCase(
        "soft", step_scenario(0.5, level=0), "custom", plant=soft, nonidealities="ideal"
    )
    (record,), _, _ = ev.evaluate({"full": ConstantPolicy(1.0)}, [case], show_progress=False)
    m = record["metrics"]
    assert m["limit_violation"] is True
    assert m["steps"] < 5000 and m["terminated_at_s"] == pytest.approx(m["steps"] * DT)


def test_atomic_write_leaves_no_partial_file(tmp_path: Path):
    target = tmp_path / "records.json"
    target.write_text("old")

    def fail(temporary: str) -> None:
        Path(temporary).write_text("half a fi")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        files.atomic_write(target, fail)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["records.json"]


# ------------------------------------------------------------------ suites and policies
def test_suites_are_well_formed():
    for name in suites.suite_names():
        cases = suites.suite(name)
        assert len({c.name for c in cases}) == len(cases), name
        for case in cases:
            ev.resolve_scenario(case)
    mismatch = suites.suite("mismatch")
    assert len(mismatch) == 8 * 5
    nominal = DVSAParams()
    for case in mismatch:
        changed = [
            f
            for f in suites.MISMATCH_FIELDS.values()
            if not math.isclose(getattr(case.plant, f), getattr(nominal, f))
        ]
        assert len(changed) == 1
        ratio = getattr(case.plant, changed[0]) / getattr(nominal, changed[0])
        assert ratio == pytest.approx(0.7) or ratio == pytest.approx(1.3)
    families = {c.family for c in suites.suite("benchmark")}
    assert {"step", "application", "disturbance", "contact", "randomized"} <= families
    with pytest.raises(ValueError, match="choose one of"):
        suites.suite("nope")


def test_validation_suite_is_the_benchmark_four_times_over_on_other_seeds():
    benchmark, validation = suites.suite("benchmark"), suites.suite("validation")
    assert [c.name for c in validation] == [c.name for c in benchmark]
    for mine, theirs in zip(validation, benchmark, strict=True):
        assert (mine.scenario, mine.family, mine.plant) == (
            theirs.scenario,
            theirs.family,
            theirs.plant,
        )
        assert mine.nonidealities == theirs.nonidealities
        assert len(mine.seeds) == 4 * len(theirs.seeds)
        assert not set(mine.seeds) & set(theirs.seeds)


def test_all_skips_the_residual_policy_without_a_model(tmp_path: Path):
    pairs, notes = pol.resolve_policies(["all"], tmp_path / "missing")
    assert [label for label, _ in pairs] == list(pol.CLASSICAL_POLICIES)
    assert notes and "residual" in notes[0]


# ------------------------------------------------------------------ CLI
@NEEDS_GAINS
def test_cli_writes_records_csv_tables_and_config(tmp_path: Path, scenario_file: Path):
    out = tmp_path / "out"
    json_path = tmp_path / "records" / "out.json"
    argv = ["--policy", "pid", "--scenario", str(scenario_file), "--seeds", "0", "1"]
    argv += ["--json", str(json_path), "--out", str(out), "--no-progress"]
    assert evaluate.main(argv) == 0
    records = json.loads(json_path.read_text())
    assert len(records) == 2
    for record, seed in zip(records, (0, 1), strict=True):
        assert {"policy", "scenario", "seed", "metrics"} <= set(record)
        assert (record["policy"], record["scenario"], record["seed"]) == ("pid", "short-step", seed)
        assert set(ev.EPISODE_KEYS) | {"segments"} == set(record["metrics"])
        assert record["metrics"]["steps"] == 500
    with open(json_path.with_suffix(".csv"), newline="") as file:
        rows = list(csv.DictReader(file))
    assert [(r["policy"], r["seed"]) for r in rows] == [("pid", "0"), ("pid", "1")]
    assert float(rows[0]["iae_nms"]) == pytest.approx(records[0]["metrics"]["iae_nms"])
    assert (out / "summary.md").read_text().startswith("| family |")
    config = json.loads((out / "config.json").read_text())
    assert config["cases"][0]["seeds"] == [0, 1]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--policy", "pidd"], "unknown policy 'pidd'; choose one of ['pid', 'gs'"),
        (["--scenario", "step-9"], "unknown scenario 'step-9'; choose one of ['step-0'"),
        (["--suite", "fast"], "unknown suite 'fast'; choose one of ['paper'"),
        (["--policy", "models/nowhere.zip"], "'models/nowhere.zip' does not exist"),
    ],
)
def test_cli_refuses_bad_names_and_lists_the_choices(argv, message, capsys, tmp_path):
    assert evaluate.main([*argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_cli_reports_a_missing_residual_model(capsys, tmp_path):
    argv = ["--policy", "residual", "--model", str(tmp_path / "none"), "--out", str(tmp_path)]
    assert evaluate.main(argv) == 2
    assert "no model at" in capsys.readouterr().err


def test_cli_reports_a_corrupt_model(capsys, tmp_path, scenario_file):
    model = tmp_path / "broken"
    model.mkdir()
    (model / "model.zip").write_bytes(b"not a zip file")
    (model / "config.json").write_text("{not json")
    argv = ["--policy", str(model), "--scenario", str(scenario_file), "--out", str(tmp_path)]
    assert evaluate.main(argv) == 2
    err = capsys.readouterr().err
    assert "evaluate.py: error:" in err and "broken" in err


def test_help_documents_every_flag_and_its_default(capsys):
    with pytest.raises(SystemExit):
        evaluate.parse_args(["--help"])
    text = capsys.readouterr().out
    for flag in ("--policy", "--scenario", "--suite", "--episodes", "--seeds", "--ideal"):
        assert flag in text
    assert "--out" in text and "runs/evaluate" in text
    assert "(default: ['all'])" in text


def test_seed_and_nonideality_flags_override_every_case():
    args = evaluate.parse_args(["--suite", "robustness", "--episodes", "3", "--ideal"])
    cases = evaluate.build_cases(args)
    assert len(cases) == len(suites.suite("robustness"))
    assert all(c.seeds == (0, 1, 2) and c.nonidealities == "ideal" for c in cases)
    argv = ["--suite", "paper", "--suite", "paper", "--scenario", "step-1", "--seeds", "5", "9"]
    cases = evaluate.build_cases(evaluate.parse_args(argv))
    paper = [c.name for c in suites.suite("paper")]
    assert [c.name for c in cases] == [*paper, "step-1 [realistic]"]  # paper once; step-1 twice
    assert all(c.seeds == (5, 9) for c in cases)
    default = evaluate.build_cases(evaluate.parse_args([]))
    assert [c.name for c in default] == [c.name for c in suites.suite("benchmark")]
