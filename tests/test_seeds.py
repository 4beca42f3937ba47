"""The multi-seed protocol: per-seed training as a function, the classical yardstick, the IQM
over seeds with its bootstrap interval, and the script end to end on a tiny budget."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.evaluation.intervals import bootstrap_interval, iqm
from dvsa_gym.files import write_json

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from test_residual import TINY  # noqa: E402


def test_iqm_is_the_mean_of_the_middle_half_as_in_rliable():
    assert iqm([1.0, 2.0, 3.0, 4.0, 100.0]) == pytest.approx(3.0)  # floor(5/4) cut each end
    assert iqm([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 100.0]) == pytest.approx(4.5)
    assert iqm([2.0, 4.0]) == pytest.approx(3.0)  # too few to cut: the mean
    with pytest.raises(ValueError, match="finite"):
        iqm([1.0, float("nan")])


def test_bootstrap_interval_contains_the_iqm_and_shrinks_to_a_point_for_equal_seeds():
    values = [0.8, 0.9, 1.0, 1.1, 1.3]
    low, high = bootstrap_interval(values)
    assert low <= iqm(values) <= high
    assert bootstrap_interval(values) == (low, high)  # seeded: the same table twice
    assert bootstrap_interval([0.9] * 5) == pytest.approx((0.9, 0.9))
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_interval(values, confidence=1.5)


def test_aggregate_divides_by_the_best_classical_per_family_and_names_the_worst_seed():
    from agents.residual.seeds import MEAN, aggregate

    episode = {
        "case": "c",
        "seed": 0,
        "step_overshoot_pct": [1.0],
        "limit_cycle": False,
        "limit_violation": False,
        "refused_switch": False,
    }
    reference = {
        "suite": "x",
        "controllers": {
            "drc-i": {
                "family_iae": {"step": 3.0},
                "mean_iae": 3.0,
                "episodes": [dict(episode, family="step", iae=3.0)],
            }
        },
        "best": {"step": {"controller": "gs", "iae": 2.0}, MEAN: {"controller": "gs", "iae": 4.0}},
    }
    results = [
        {
            "seed": s,
            "status": "finished",
            "family_iae": {"step": iae},
            "mean_iae": iae,
            "episodes": [dict(episode, family="step", iae=iae)],
            "selected": {"ratios": {"worst": score}},
        }
        for s, iae, score in ((0, 1.0, 0.9), (1, 3.0, 0.7), (2, 2.0, 1.2))
    ]
    table = aggregate(results, reference)
    step, mean = table["rows"]
    assert step["ratios"] == {"0": 0.5, "1": 1.5, "2": 1.0}
    assert step["base_ratio"] == pytest.approx(1.5)  # the base alone, on the same scale
    assert step["worst_seed"] == 1 and step["worst_ratio"] == pytest.approx(1.5)
    assert step["meets_worst_floor"] is False
    assert mean["family"] == MEAN and mean["iqm"] == pytest.approx(0.5)
    assert table["chosen_seed"] == 1  # lowest validation score, whatever the test suite says


def test_seeds_script_runs_two_seeds_end_to_end_on_a_tiny_budget(tmp_path):
    import seeds

    out = tmp_path / "seeds"
    code = seeds.main(
        ["--seeds", "0", "1", "--suite", "smoke", "--jobs", "2", "--out", str(out), "--", *TINY]
    )
    assert code == 0
    table = json.loads((out / "seeds.json").read_text())
    assert [s["seed"] for s in table["seeds"]] == [0, 1]
    assert all(s["status"] == "finished" for s in table["seeds"])
    families = [row["family"] for row in table["rows"]]
    assert families == ["step", "disturbance", "all cases"]
    for row in table["rows"]:
        assert set(row["ratios"]) == {"0", "1"}
        assert row["ci"][0] <= row["iqm"] <= row["ci"][1]
        assert np.isfinite(row["best_classical_iae"])
    assert (out / "seeds.png").stat().st_size > 0
    assert "| step |" in (out / "seeds.md").read_text()
    for seed in (0, 1):  # each seed its own model folder and TensorBoard folder
        assert (out / f"seed-{seed}" / "model.zip").is_file()
        assert list((out / "runs" / f"seed-{seed}").rglob("events.out.tfevents*"))
        result = json.loads((out / f"seed-{seed}" / "result.json").read_text())
        assert result["seed"] == seed and result["num_timesteps"] >= 256
    assert seeds.main(["--out", str(out), "--aggregate-only"]) == 0
    # a trained folder scored again (benchmarks/score_model.py) gives the seed's own result
    from agents.residual.seeds import score_folder

    again = score_folder(out / "seed-1", "smoke", seed=1)
    first = json.loads((out / "seed-1" / "result.json").read_text())
    assert again["family_iae"] == first["family_iae"] and again["mean_iae"] == first["mean_iae"]
    assert again["selected"] == first["selected"] and again["seed"] == 1
    # such a result.json (no TensorBoard folder named) joins the aggregate, without a curve
    write_json(out / "seed-1" / "result.json", again)
    assert seeds.main(["--out", str(out), "--aggregate-only"]) == 0
    assert not json.loads((out / "seeds.json").read_text())["seeds"][1].get("curve")


def test_learning_curves_are_read_from_tensorboard_and_plotted_per_seed(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    from agents.residual.seeds import CURVE_TAGS, plot_curves, validation_curve

    logdir = tmp_path / "runs" / "seed-0"
    writer = SummaryWriter(str(logdir / "ppo_1"))
    for step, (score, mean) in {500: (1.3, 1.05), 1000: (1.1, 0.9)}.items():
        writer.add_scalar(CURVE_TAGS[0], score, step)
        writer.add_scalar(CURVE_TAGS[1], mean, step)
    writer.add_scalar(CURVE_TAGS[0], 2.0, 1500)  # half a point (no mean term): left out
    writer.close()
    curve = validation_curve(logdir)
    assert np.allclose(curve, [[500, 1.3, 1.05], [1000, 1.1, 0.9]])
    assert validation_curve(tmp_path / "nothing-here") == []
    path = tmp_path / "curves.png"
    assert not plot_curves({"seeds": [{"seed": 0, "curve": []}]}, path) and not path.exists()
    assert plot_curves({"seeds": [{"seed": 0, "curve": curve}]}, path)
    assert path.stat().st_size > 0


def test_the_chosen_seed_is_ranked_by_the_key_its_runs_selected_with():
    from agents.residual.seeds import chosen_by_validation

    def seed(s: int, worst: float, excess: float | None = None) -> dict:
        selected = {"decisions": 1, "ratios": {"worst": worst}}
        if excess is not None:
            selected.update(overshoot_margin_pp=1.0, overshoot_excess_pp=excess)
        return {"seed": s, "status": "finished", "selected": selected}

    assert chosen_by_validation([seed(0, 1.0), seed(1, 0.9)]) == 1  # Eq. (RL5): lowest S
    # Eq. (RL5″): the seed within the overshoot margin wins over a lower S beyond it
    assert chosen_by_validation([seed(0, 1.0, excess=0.5), seed(1, 0.9, excess=1.5)]) == 0
    failed = {"seed": 2, "status": "failed", "selected": None}
    assert chosen_by_validation([failed]) is None
