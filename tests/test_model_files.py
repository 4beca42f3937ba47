"""Specification of model files and training runs (issue 12): a model folder binds its config
to its weights, a resume checks everything before it writes anything, a killed run leaves a
loadable folder, loading for evaluation runs nothing from the file, CLI values are checked.

Each test reproduces one finding of issue 12 (numbers in the test's docstring)."""

from __future__ import annotations

import base64
import importlib.util
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_residual import TINY

import train
from agents.residual import load_policy
from agents.residual.modelfile import RECORD_ENTRY, read_record, temporary_files

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "models" / "residual"
SHIPPED_PURE_RL = ROOT / "models" / "pure-rl"
_spec = importlib.util.spec_from_file_location("evaluate", ROOT / "evaluate.py")
evaluate = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("evaluate", evaluate)
_spec.loader.exec_module(evaluate)


def _tiny_run(out: Path, logs: Path, *extra: str) -> list[str]:
    args = [*TINY, "--base", "none", "--out", str(out), "--logdir", str(logs), *extra]
    assert train.main(args) == 0
    return args


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _short_scenario(tmp_path: Path) -> Path:
    from dvsa_gym.scenarios import ReferenceSegment, Scenario

    scenario = Scenario("short step", 0.02, (ReferenceSegment.step(0.0, 1.0),), initial_level=1)
    path = tmp_path / "short.json"
    path.write_text(json.dumps(scenario.to_dict()))
    return path


# ------------------------------------------------------------------ finding 1
def test_a_failed_resume_writes_nothing_and_keeps_the_selection_record(tmp_path, monkeypatch):
    """Finding 1: a resume from a truncated checkpoint, a missing file or into a folder with a
    corrupt config.json is refused (status 2) and leaves every file as it was."""
    out = tmp_path / "model"
    args = _tiny_run(out, tmp_path / "runs")
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "finished" and config["selected"]["mean_reward"] < 0
    for name in ("model.zip", "checkpoint.zip", "final.zip"):  # each one bound, each recorded
        assert config["files"][name]["sha256"] == read_record(out / name)["weights_sha256"]
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes((out / "checkpoint.zip").read_bytes()[:2000])
    before = _snapshot(out)
    assert train.main([*args, "--resume", str(truncated)]) == 2
    assert _snapshot(out) == before  # config.json keeps status, num_timesteps and selected
    with pytest.raises(SystemExit) as exit_:
        train.parse_args([*args, "--resume", str(tmp_path / "missing.zip")])
    assert exit_.value.code == 2
    (out / "config.json").write_text("{not json")
    before = _snapshot(out)
    assert train.main([*args, "--resume", str(out / "checkpoint.zip")]) == 2
    assert _snapshot(out) == before


def test_an_exception_in_training_is_recorded_as_failed(tmp_path, monkeypatch):
    """Finding 6: the status says what happened; an exception is ``failed`` with its error."""
    import agents.residual.training as training

    def explode(self):
        if self.n_calls == 10:
            raise RuntimeError("boom")
        return True

    monkeypatch.setattr(training.AtomicCheckpoint, "_on_step", explode)
    out = tmp_path / "model"
    with pytest.raises(RuntimeError, match="boom"):
        train.main([*TINY, "--base", "none", "--out", str(out), "--logdir", str(tmp_path / "r")])
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "failed" and "boom" in config["error"]
    assert config["sessions"][-1]["status"] == "failed" and "process" not in config


def test_kill_9_leaves_a_loadable_folder_that_resume_cleans_and_reports(tmp_path):
    """Findings 1 and 6: kill -9 mid-run leaves the last complete saves, loadable; the next
    evaluation says the run was interrupted; the resume removes the temporary files of
    ``atomic_write``, records the killed session as interrupted, and does not call unvalidated
    weights a kept model."""
    out, logs = tmp_path / "model", tmp_path / "runs"
    args = [*TINY, "--base", "none", "--out", str(out), "--logdir", str(logs)]
    args[args.index("--timesteps") + 1] = "10000000"  # runs until it is killed
    args[args.index("--eval-freq") + 1] = "100000000"  # never validates: model.zip is "last"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), *args],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        for _ in range(1200):  # until the second checkpoint of the run is written
            config_file = out / "config.json"
            if (out / "checkpoint.zip").is_file() and config_file.is_file():
                files = json.loads(config_file.read_text()).get("files", {})
                if files.get("checkpoint.zip", {}).get("num_timesteps", 0) >= 256:
                    break
            assert process.poll() is None, "train.py ended before it was killed"
            time.sleep(0.5)
        else:
            pytest.fail("no checkpoint was written")
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    stray = out / ".checkpoint.k9x2ab7q.zip"  # what a kill inside model.save leaves
    stray.write_bytes(b"half a zip")
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "training"
    # the kill itself may have left a real temporary file too (if it fell inside a save)
    assert stray in temporary_files(out)
    checkpoint = read_record(out / "checkpoint.zip")  # the last complete save
    assert checkpoint["role"] == "checkpoint" and checkpoint["num_timesteps"] >= 256

    resume = [*args, "--resume", str(out / "checkpoint.zip")]
    resume[resume.index("--timesteps") + 1] = str(checkpoint["num_timesteps"] + 128)
    assert train.main(resume) == 0
    assert not stray.exists() and temporary_files(out) == []
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "finished"
    assert config["sessions"][0]["status"].startswith("interrupted (killed")
    assert config["files"]["model.zip"]["role"] == "last" and "not validated" in config["model"]
    policy = load_policy(out)
    action, _ = policy.predict(np.zeros((2, 13)))
    assert np.isfinite(action["motor"]).all() and policy.notes == ()


def test_evaluate_reports_a_killed_run_as_interrupted(tmp_path):
    """Finding 6: a folder left at ``training`` by a process that is gone loads, with a note."""
    folder = tmp_path / "residual"
    shutil.copytree(SHIPPED, folder)
    config = json.loads((folder / "config.json").read_text())
    config.update(status="training", process={"pid": 2**22 + 12345, "host": os.uname().nodename})
    (folder / "config.json").write_text(json.dumps(config))
    (note,) = load_policy(folder).notes
    assert "interrupted (killed" in note


# ------------------------------------------------------------------ finding 2
def _edited_copy(tmp_path: Path, edit) -> Path:
    folder = tmp_path / "residual"
    shutil.copytree(SHIPPED, folder)
    config = json.loads((folder / "config.json").read_text())
    edit(config)
    (folder / "config.json").write_text(json.dumps(config))
    return folder


def test_a_model_folder_binds_its_config_to_its_weights(tmp_path, capsys):
    """Finding 2: an edited config.json, or other weights under it, are refused by load_policy
    and evaluate.py with the differing field named."""

    def to_pure_rl(config):
        config["residual"]["base"] = config["signature"]["base"] = "none"

    base = json.loads((SHIPPED / "config.json").read_text())["residual"]["base"]
    folder = _edited_copy(tmp_path / "a", to_pure_rl)
    with pytest.raises(ValueError, match=rf"residual\.base is 'none' in the config, '{base}'"):
        load_policy(folder)
    code = evaluate.main(["--policy", str(folder), "--scenario", str(_short_scenario(tmp_path))])
    assert code == 2 and "residual.base" in capsys.readouterr().err

    def only_base(config):
        config["residual"]["base"] = "none"

    with pytest.raises(ValueError, match=r"signature\.base"):
        load_policy(_edited_copy(tmp_path / "b", only_base))

    swapped = _edited_copy(tmp_path / "c", lambda config: None)
    shutil.copyfile(SHIPPED_PURE_RL / "model.zip", swapped / "model.zip")  # pure-RL weights
    with pytest.raises(ValueError, match=rf"residual\.base is '{base}' in the config, 'none'"):
        load_policy(swapped)

    same_task = _edited_copy(tmp_path / "d", lambda config: None)
    with zipfile.ZipFile(SHIPPED / "model.zip") as source:
        record = json.loads(source.read(RECORD_ENTRY))
        with zipfile.ZipFile(same_task / "model.zip", "w") as target:
            for info in source.infolist():
                data = source.read(info.filename)
                if info.filename == "policy.pth":
                    data = data[:-8] + bytes(8)  # other weights under the same record
                target.writestr(info, data)
    assert record["weights_sha256"]
    with pytest.raises(ValueError, match="weights_sha256"):
        load_policy(same_task)


def test_a_model_folder_may_set_only_the_shaper_apart_from_training(tmp_path):
    """config.json's ``deploy`` sets the inference-only fields (Eq. RL8′'s anchor) over the
    trained config, with a note; any other field, or a value out of range, is refused with the
    field named, and so is the same through ``load_policy(deploy=...)``."""
    trained = load_policy(SHIPPED).config.hold_change_anchor
    assert trained == "value"

    def reversal(config):
        config["deploy"] = {"hold_change_anchor": "zero-on-reversal"}

    policy = load_policy(_edited_copy(tmp_path / "a", reversal))
    assert policy.config.hold_change_anchor == "zero-on-reversal"
    assert policy.config.base == load_policy(SHIPPED).config.base
    (note,) = policy.notes
    assert "deployed with hold_change_anchor = 'zero-on-reversal' (trained with 'value')" in note
    zero = load_policy(SHIPPED, deploy={"hold_change_anchor": "zero"})
    assert zero.config.hold_change_anchor == "zero"

    def other_base(config):
        config["deploy"] = {"base": "gs"}

    with pytest.raises(ValueError, match=r"field deploy\.base cannot be set apart from training"):
        load_policy(_edited_copy(tmp_path / "b", other_base))

    def unknown_anchor(config):
        config["deploy"] = {"hold_change_anchor": "middle"}

    with pytest.raises(ValueError, match=r"config\.json: field deploy: hold_change_anchor must be"):
        load_policy(_edited_copy(tmp_path / "c", unknown_anchor))
    with pytest.raises(ValueError, match="deploy: hold_change_anchor must be one of"):
        load_policy(SHIPPED, deploy={"hold_change_anchor": "middle"})


def _train_tiny_deploy_run(out: Path, logs: Path, monkeypatch) -> list[str]:
    """A tiny run on the tiny suite with ``--deploy-hold-change-anchor zero``; the list it
    returns gets the anchor of every family validator built from then on (the test's spy)."""
    from test_residual import _tiny_suite

    import agents.evaluation.suites as suites
    from agents.residual import validation

    scored = []
    original = validation.FamilyValidator.__init__

    def spy(self, config, *args, **kwargs):
        scored.append(config.hold_change_anchor)
        original(self, config, *args, **kwargs)

    monkeypatch.setattr(validation.FamilyValidator, "__init__", spy)
    monkeypatch.setattr(suites, "suite", lambda name: _tiny_suite())
    args = [*TINY[:-2], "--selection", "families", "--base", "drc-i", "--out", str(out)]
    args += ["--logdir", str(logs), "--deploy-hold-change-anchor", "zero"]
    assert train.main(args) == 0
    return scored


def test_train_deploy_anchor_selects_as_deployed_and_binds_the_model_as_trained(
    tmp_path, monkeypatch
):
    """``--deploy-hold-change-anchor``: the family validator scores the models with that anchor,
    the model file stays bound to the trained config (``value``), and config.json's ``deploy``
    makes ``load_policy`` run it with the deploy anchor."""
    out = tmp_path / "model"
    scored = _train_tiny_deploy_run(out, tmp_path / "runs", monkeypatch)
    assert "zero" in scored and "value" not in scored
    config = json.loads((out / "config.json").read_text())
    assert config["deploy"] == {"hold_change_anchor": "zero"}
    assert config["residual"]["hold_change_anchor"] == "value"
    # a task record leaves out a later field at its earlier value (FIELDS_ADDED_LATER)
    assert read_record(out / "model.zip")["residual"].get("hold_change_anchor", "value") == "value"
    assert load_policy(out).config.hold_change_anchor == "zero"


def test_the_deploy_anchor_changes_what_is_selected_on_not_what_is_trained(tmp_path, monkeypatch):
    """``--deploy-hold-change-anchor`` acts only in validation (its own engine and seeds): the
    same run without it trains the same weights, so a deploy run's models are the defaults'
    (docs/envelope.md, "Eq. RL8′ at deployment only", one pass)."""
    import torch

    _train_tiny_deploy_run(tmp_path / "deploy", tmp_path / "runs-deploy", monkeypatch)
    args = [*TINY[:-2], "--selection", "families", "--base", "drc-i"]
    args += ["--out", str(tmp_path / "plain"), "--logdir", str(tmp_path / "runs-plain")]
    assert train.main(args) == 0

    def weights(folder):
        with zipfile.ZipFile(folder / "final.zip") as archive:
            return torch.load(io.BytesIO(archive.read("policy.pth")), map_location="cpu")

    deploy, plain = weights(tmp_path / "deploy"), weights(tmp_path / "plain")
    assert deploy.keys() == plain.keys()
    assert all(torch.equal(deploy[name], plain[name]) for name in deploy)


def test_reselect_scores_a_deploy_runs_models_as_trained_at_the_decisions_named(
    tmp_path, monkeypatch
):
    """``benchmarks/reselect.py --decisions``: the validated models of a run trained with
    ``--deploy-hold-change-anchor`` are scored as trained (``value``) unless a ``--deploy-*`` flag
    is given, only at the decisions named; a decisions value with no model is refused by name."""
    from test_residual import _tiny_suite

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import reselect

    monkeypatch.setattr(reselect, "suite", lambda name: _tiny_suite())
    out = tmp_path / "seed-0"
    scored = _train_tiny_deploy_run(out, tmp_path / "runs", monkeypatch)
    validated = sorted(int(p.stem) for p in (out / "evaluated").glob("*.zip"))
    assert validated
    scored.clear()
    result = reselect.reselect_seed(out, 1.0, 0.8, None, None, validated[-1:])
    assert set(scored) == {"value"}
    assert [m["decisions"] for m in result["models"]] == validated[-1:]
    assert reselect.result_file(out, None, validated[-1:]).name == (
        f"reselected-at-{validated[-1]}.json"
    )
    scored.clear()
    deployed = reselect.reselect_seed(
        out, 1.0, 0.8, None, {"hold_change_anchor": "zero"}, validated[-1:]
    )
    assert "zero" in scored
    assert deployed["models"][0]["ratios"]["worst"] == pytest.approx(
        read_record(out / "evaluated" / f"{validated[-1]}.zip")["selected"]["ratios"]["worst"]
    )
    with pytest.raises(ValueError, match=r"--decisions: .* no validated model at \[1\]"):
        reselect.reselect_seed(out, 1.0, 0.8, None, None, [1])


def test_resume_with_another_task_is_refused_unless_overridden(tmp_path):
    """Finding 2: ``--resume`` with a task flag that differs from the checkpoint's is refused
    (nothing written) unless --override-config, which is recorded."""
    out = tmp_path / "model"
    args = _tiny_run(out, tmp_path / "runs")
    resume = [*args, "--resume", str(out / "checkpoint.zip"), "--timesteps", "384"]
    gs = [*resume, "--base", "gs"]
    before = _snapshot(out)
    assert train.main(gs) == 2
    assert _snapshot(out) == before
    assert train.main([*gs, "--override-config"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["residual"]["base"] == "gs"
    (override,) = config["overrides"]
    assert (override["field"], override["from"], override["to"]) == ("residual.base", "none", "gs")
    assert read_record(out / "model.zip")["residual"]["base"] == "gs"
    assert load_policy(out).config.base == "gs"


# ------------------------------------------------------------------ finding 7
class _Payload:
    """Unpickling it writes a marker file: the code a downloaded model could run."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "ran"))


def test_evaluating_a_model_runs_nothing_from_its_pickled_data(tmp_path):
    """Finding 7: a pickled payload planted in a model zip's ``data`` is not run by
    evaluate.py, which still scores the model (SB3's full loader, used by --resume only, would
    run it: the payload is real)."""
    import cloudpickle
    from stable_baselines3 import PPO

    marker = tmp_path / "marker.txt"
    folder = tmp_path / "residual"
    shutil.copytree(SHIPPED, folder)
    model = folder / "model.zip"
    planted = tmp_path / "planted.zip"
    with zipfile.ZipFile(model) as source, zipfile.ZipFile(planted, "w") as target:
        for info in source.infolist():
            data = source.read(info.filename)
            if info.filename == "data":
                fields = json.loads(data)
                serialized = base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode()
                fields["policy_class"] = {":type:": "x", ":serialized:": serialized}
                data = json.dumps(fields).encode()
            target.writestr(info, data)
    shutil.move(planted, model)
    try:  # SB3's full loader (what --resume uses) runs the payload
        PPO.load(model, device="cpu")
    except Exception:
        pass
    assert marker.read_text() == "ran"
    marker.unlink()

    scenario = _short_scenario(tmp_path)
    out = tmp_path / "eval"
    code = evaluate.main(
        ["--policy", str(folder), "--scenario", str(scenario), "--out", str(out), "--no-plots"]
    )
    assert code == 0 and not marker.exists()
    (record,) = json.loads((out / "records.json").read_text())
    assert record["policy"] == "residual" and np.isfinite(record["metrics"]["iae_nms"])


@pytest.mark.parametrize("folder", [SHIPPED, SHIPPED_PURE_RL], ids=["residual", "pure-rl"])
def test_the_rebuilt_shipped_policy_acts_as_sb3s_loaded_model(folder):
    """Finding 7: the policy rebuilt from JSON with tensors only gives SB3's actions exactly
    (SB3's full load of our own shipped file is the reference)."""
    import torch
    from stable_baselines3 import PPO

    reference = PPO.load(folder / "model.zip", device="cpu")
    policy = load_policy(folder)
    for name, tensor in reference.policy.state_dict().items():
        torch.testing.assert_close(policy.model.policy.state_dict()[name], tensor, rtol=0, atol=0)
    obs = np.random.default_rng(1).normal(0, 2, (256, 25)).astype(np.float32)
    expected, _ = reference.predict(obs, deterministic=True)
    np.testing.assert_array_equal(policy._actors[True](obs), expected.reshape(-1))
    config = json.loads((folder / "config.json").read_text())
    assert (
        config["files"]["model.zip"]["sha256"]
        == read_record(folder / "model.zip")["weights_sha256"]
    )


def test_a_model_without_a_record_is_refused_with_the_way_to_bind_it(tmp_path):
    """Finding 7: a format-1 zip (no record) is not loaded by guessing from its pickles."""
    folder = tmp_path / "old"
    shutil.copytree(SHIPPED, folder)
    with zipfile.ZipFile(SHIPPED / "model.zip") as source:
        with zipfile.ZipFile(folder / "model.zip", "w") as target:
            for info in source.infolist():
                if info.filename != RECORD_ENTRY:
                    target.writestr(info, source.read(info.filename))
    with pytest.raises(ValueError, match="rebind"):
        load_policy(folder)


# ------------------------------------------------------------------ finding 5 (CLI values)
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--random-duration", "-1"], "--random-duration: must be > 0"),
        (["--checkpoint-freq", "0"], "--checkpoint-freq: must be >= 1"),
        (["--checkpoint-freq", "-1"], "--checkpoint-freq: must be >= 1"),
        (["--timesteps", "2.5"], "--timesteps: must be an integer"),
        (["--resume", "/nonexistent.zip"], "--resume /nonexistent.zip: no such file"),
        (["--override-config"], "--override-config needs --resume"),
    ],
)
def test_train_cli_values_are_checked_by_argparse(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        train.parse_args(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and message in err and ".zip.zip" not in err


def test_train_config_file_values_are_checked(tmp_path, capsys):
    path = tmp_path / "options.json"
    path.write_text(json.dumps({"checkpoint_freq": 0}))
    with pytest.raises(SystemExit) as exit_:
        train.parse_args(["--config", str(path)])
    assert exit_.value.code == 2 and "--checkpoint-freq" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seeds", "-1"], "--seeds: must be >= 0"),
        (["--episodes", "0"], "--episodes: must be >= 1"),
    ],
)
def test_evaluate_cli_values_are_checked_by_argparse(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        evaluate.parse_args(argv)
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_the_shipped_residual_is_a_run_of_train_pys_defaults():
    """The README says ``models/residual`` is ``python train.py``'s recipe: every option of its
    run but the seed and the paths is train.py's default now (a default that changes without a
    newly shipped model, or a model shipped from another recipe, fails here). An option added
    after the run is read at the value such runs had (``FIELDS_ADDED_LATER`` for the task,
    ``OPTIONS_BEFORE_THEY_EXISTED`` for training options)."""
    from agents.residual.config import FIELDS_ADDED_LATER
    from agents.residual.run import OPTIONS_BEFORE_THEY_EXISTED

    run = json.loads((SHIPPED / "config.json").read_text())["options"]
    earlier = {**FIELDS_ADDED_LATER, **OPTIONS_BEFORE_THEY_EXISTED}
    run = {**{k: v for k, v in earlier.items() if k not in run}, **run}
    defaults = train.parse_args([])
    per_run = {"seed", "logdir", "out", "validation_reference"}
    per_run |= {"resume", "override_config", "given"}
    differing = {
        key: (run.get(key), value)
        for key, value in defaults.items()
        if key not in per_run and run.get(key) != value
    }
    assert differing == {}
