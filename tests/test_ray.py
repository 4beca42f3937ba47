"""Seeds and sweeps on Ray (issue 16): the optional extra, two seeds through a local Ray instance
into their own folders and the per-family IQM table, a trial whose worker is killed, and the
sweep file's checks."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from test_residual import TINY  # noqa: E402

HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(
    not HAVE_RAY, reason='the ray extra is not installed (pip install -e ".[ray]")'
)


@pytest.fixture
def without_ray(monkeypatch):
    """Ray absent, whether or not it is installed: ``import ray`` raises ImportError."""
    for name in [m for m in sys.modules if m == "ray" or m.startswith("ray.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "ray", None)


@pytest.mark.parametrize("command", ["train", "sweep"])
def test_ray_without_the_extra_says_how_to_install_it_and_exits_2(
    command, without_ray, tmp_path, capsys
):
    if command == "train":
        import train

        code = train.main(["--seeds", "0", "1", "--ray", "--out", str(tmp_path), *TINY])
    else:
        import sweep

        code = sweep.main(["--seeds", "0", "1", "--out", str(tmp_path), "--", *TINY])
    assert code == 2
    assert 'pip install -e ".[ray]"' in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing was trained


def test_seeds_without_ray_is_refused_and_plain_training_needs_no_ray(without_ray, capsys):
    import train

    assert train.main(["--seeds", "0", "1"]) == 2
    assert "--ray" in capsys.readouterr().err
    assert train.parse_args(TINY)["timesteps"] == 256  # the ordinary CLI imports no ray


def test_sweep_file_is_checked_and_its_grid_expands_into_groups(tmp_path):
    import train
    from agents.residual.sweep import expand_grid, group_name, load_sweep

    path = tmp_path / "sweep.json"
    path.write_text(json.dumps({"grid": {"residual_scale": [0.1, 0.2], "base": ["drc-i", "gs"]}}))
    grid = load_sweep(path, list(train.DEFAULTS))["grid"]
    points = expand_grid(grid)
    assert len(points) == 4 and points[1] == {"residual_scale": 0.1, "base": "gs"}
    assert group_name(points[1]) == "residual_scale=0.1,base=gs"
    assert expand_grid({}) == [{}]
    for bad, message in (
        ({"grid": {"residual_scal": [0.1]}}, "residual_scal"),
        ({"grid": {"base": "gs"}}, "non-empty list"),
        ({"seed": [0]}, "unknown keys"),
        ({"grid": {"base": ["gs"]}, "search": {"space": {"base": {"choice": ["gs"]}}}}, "either"),
    ):
        path.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=message):
            load_sweep(path, list(train.DEFAULTS))


@needs_ray
def test_search_space_maps_to_tune_domains():
    from ray import tune

    from agents.residual.ray_runner import search_space

    space = search_space(
        {"residual_scale": {"loguniform": [0.05, 0.5]}, "base": {"choice": ["drc-i", "gs"]}}
    )
    assert isinstance(space["residual_scale"], tune.search.sample.Float)
    assert space["base"].categories == ["drc-i", "gs"]
    with pytest.raises(ValueError, match="search.space.base"):
        search_space({"base": {"one_of": ["gs"]}})


@needs_ray
def test_two_seeds_run_through_ray_locally_into_their_folders_and_the_iqm_table(tmp_path):
    import sweep

    out = tmp_path / "ray"
    code = sweep.main(
        ["--seeds", "0", "1", "--suite", "smoke", "--num-cpus", "2", "--out", str(out)]
        + ["--", *TINY]
    )
    assert code == 0
    table = json.loads((out / "seeds.json").read_text())
    assert [s["seed"] for s in table["seeds"]] == [0, 1]
    assert all(s["status"] == "finished" for s in table["seeds"])
    assert [row["family"] for row in table["rows"]] == ["step", "disturbance", "all cases"]
    for row in table["rows"]:
        assert set(row["ratios"]) == {"0", "1"}
    assert "| step |" in (out / "seeds.md").read_text()
    assert (out / "seeds.png").stat().st_size > 0
    pids = set()
    for seed in (0, 1):  # each seed its own model folder and TensorBoard folder
        assert (out / f"seed-{seed}" / "model.zip").is_file()
        assert list((out / "runs" / f"seed-{seed}").rglob("events.out.tfevents*"))
        result = json.loads((out / f"seed-{seed}" / "result.json").read_text())
        assert result["seed"] == seed and result["num_timesteps"] >= 256
        pids.add(result["pid"])
    assert os.getpid() not in pids  # trained in Ray workers, not in this process


def _kill_when_training(folder: Path, killed: list[int], timeout_s: float = 240.0) -> None:
    """SIGKILL the worker process training into ``folder`` as soon as config.json names it."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not killed:
        try:
            config = json.loads((folder / "config.json").read_text())
        except (OSError, ValueError):
            time.sleep(0.2)
            continue
        pid = (config.get("process") or {}).get("pid")
        if config.get("status") == "training" and isinstance(pid, int):
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
        time.sleep(0.2)


@needs_ray
@pytest.mark.parametrize("retries", [0, 1])
def test_a_trial_whose_worker_is_killed_is_failed_or_retried_and_the_other_completes(
    retries, tmp_path
):
    import train
    from agents.residual.sweep import run_seeds

    out = tmp_path / "kill"
    killed: list[int] = []
    killer = threading.Thread(target=_kill_when_training, args=(out / "seed-0", killed))
    killer.start()
    options = train.parse_args([*TINY, "--timesteps", "1024"])
    code = run_seeds(options, [0, 1], out, "smoke", "test", num_cpus=2, retries=retries)
    killer.join()
    assert killed, "the trial of seed 0 was never seen training"
    table = json.loads((out / "seeds.json").read_text())
    status = {s["seed"]: s for s in table["seeds"]}
    assert status[1]["status"] == "finished"  # the other trial's results are complete
    assert (out / "seed-1" / "model.zip").is_file()
    assert json.loads((out / "seed-1" / "result.json").read_text())["family_iae"]
    if retries == 0:
        assert code == 1
        assert status[0]["status"] == "failed"
        assert "Worker" in status[0]["error"] or "died" in status[0]["error"]
        assert all(set(row["ratios"]) == {"1"} for row in table["rows"])
        assert "| 0 | failed |" in (out / "seeds.md").read_text()
    else:  # Ray ran it again from scratch in a fresh worker
        assert code == 0
        assert status[0]["status"] == "finished"
        assert json.loads((out / "seed-0" / "result.json").read_text())["pid"] != killed[0]


@needs_ray
def test_tune_search_samples_the_space_and_ranks_trials_by_the_validation_score(tmp_path):
    from agents.residual import ray_runner

    def fake_train_seed(options):  # a trial's result shape, without training
        score = options["residual_scale"] if options["base"] == "gs" else 1.0
        return {"seed": options["seed"], "status": "finished", "out": options["out"],
                "selected": {"ratios": {"worst": score}}}  # fmt: skip

    ray_runner.connect(num_cpus=2)
    try:
        results = ray_runner.tune_search(
            {"seed": 0, "residual_scale": 0.2, "base": "drc-i"},
            {"residual_scale": {"uniform": [0.05, 0.5]}, "base": {"grid_search": ["drc-i", "gs"]}},
            lambda config, trial: {**config, "out": str(tmp_path / trial)},
            storage=tmp_path / "tune",
            num_samples=2,
            function=fake_train_seed,
        )
    finally:
        ray_runner.shutdown()
    assert len(results) == 4  # 2 samples x the grid of 2 bases
    assert sorted(r["params"]["base"] for r in results) == ["drc-i", "drc-i", "gs", "gs"]
    assert all(0.05 <= r["params"]["residual_scale"] <= 0.5 for r in results)
    assert all(r["status"] == "finished" for r in results)
