"""Model selection replayed on a finished run's validated models (``evaluated/*.zip``), with
Eq. (RL5″)'s overshoot check (docs/residual.md, "Model selection"): what a run trained with
``--selection-overshoot-margin PP`` keeps. Selection does not feed back into training (the
validator has its own engine and seeds, and the policy is only read), so a run with the option
trains the same models and keeps the first in this order. Reads ``validation-envelope`` only.

    python benchmarks/reselect.py models/seeds-applied-8m --margin 1 --mean-target 0.8

For every seed folder ``DIR/seed-<s>`` it scores each validated model on the run's validation
suite (:class:`agents.residual.validation.FamilyValidator`, with the overshoot), checks that S
is the one the run logged, and prints each model's S, mean ratio, worst family and overshoot
excess, and the model Eq. (RL5″) keeps. ``DIR/seed-<s>/reselected.json`` gets every number
(written atomically). When the validation suite has changed since the run (the run's
``validation_reference.json`` holds other families), ``--validation-reference FILE`` names where
the classical scores on today's suite are read from or written to.

    python benchmarks/reselect.py models/seeds-rerun --deploy-hold-change-anchor zero-on-reversal

scores the validated models with Eq. RL8's band centred so at inference (docs/residual.md,
"Deployment"); the logged S is then the one as trained, so ``|S - logged S|`` is what the anchor
changes, and the result goes to ``reselected-deploy-<anchor>.json``. ``--export`` with the same
flag exports those models with ``deploy`` in their config.json.

    python benchmarks/reselect.py models/seeds-deploy --seeds 0 --decisions 5999616

scores only the validated models at those decisions (a check of a few models, not a
re-selection: "kept" is then the best of those), as trained unless a ``--deploy-*`` flag is
given; the result goes to ``reselected-at-<decisions>.json``.

    python benchmarks/reselect.py models/seeds-applied-8m --export models/seeds-reselected-8m \
        --score test

``--export OUT`` (after a run of the above) writes each seed's kept model as a model folder
``OUT/seed-<s>`` (``model.zip``, the validated file unchanged, and a ``config.json`` bound to it
whose ``selected`` is the Eq. RL5″ record and ``reselected`` says where it came from);
``--score SUITE`` then scores it as ``benchmarks/seeds.py`` does (``OUT/seed-<s>/result.json``,
with ``OUT/reference.json`` copied from DIR), so ``python benchmarks/seeds.py --out OUT
--aggregate-only`` aggregates them.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.classical import CONTROLLER_NAMES  # noqa: E402
from agents.evaluation.suites import suite  # noqa: E402
from agents.residual.config import HOLD_CHANGE_ANCHORS, deployed, load_config  # noqa: E402
from agents.residual.modelfile import load_model_file, read_record  # noqa: E402
from agents.residual.policy import model_actor  # noqa: E402
from agents.residual.run import deploy_of, validation_suite_of  # noqa: E402
from agents.residual.validation import (  # noqa: E402
    FamilyValidator,
    check_mean_target,
    check_overshoot_margin,
    classical_scores,
    overshoot_excess,
    overshoot_excesses,
    selection_key,
    selection_score,
)
from dvsa_gym.files import write_json  # noqa: E402


def result_file(folder: Path, deploy: dict | None, decisions: list[int] | None = None) -> Path:
    """Where a seed's re-selection is written: ``reselected.json``, or with a deploy override
    ``reselected-deploy-<value>.json``; ``-at-<decisions>`` added when only those were scored."""
    name = "reselected"
    if deploy:
        name += "-deploy-" + "-".join(str(v) for v in deploy.values())
    if decisions:
        name += "-at-" + "-".join(str(d) for d in decisions)
    return folder / f"{name}.json"


def reselect_seed(
    folder: Path,
    margin: float,
    mean_target: float,
    reference: Path | None,
    deploy: dict | None,
    decisions: list[int] | None = None,
):
    """Every validated model of one run folder (or those at ``decisions``), scored and ranked by
    Eq. (RL5″), with the inference-only fields of ``deploy`` (docs/residual.md, "Deployment") if
    given. ValueError names a decisions value that has no validated model."""
    data = load_config(folder)
    config, options = data["config"], data.get("options", {})
    cases = suite(validation_suite_of(options))
    validator = FamilyValidator(deployed(config, deploy, "--deploy-*"), cases, overshoot=True)
    classical = classical_scores(
        config, CONTROLLER_NAMES, None if reference is None else str(reference), cases
    )
    base = validator.run_base()  # with its step overshoots (a reference file may lack them)
    files = sorted(folder.glob("evaluated/*.zip"), key=lambda p: int(p.stem))
    if decisions:
        missing = sorted(set(decisions) - {int(p.stem) for p in files})
        if missing:
            raise ValueError(
                f"--decisions: {folder} has no validated model at {missing}; it has "
                f"{[int(p.stem) for p in files]}"
            )
        files = [p for p in files if int(p.stem) in decisions]
    rows = []
    for model_file in files:
        scores = validator.run(model_actor(load_model_file(model_file, config).policy))
        ratios = selection_score(scores, base, classical, mean_target)
        logged = (read_record(model_file).get("selected") or {}).get("ratios", {})
        record = {
            "decisions": int(model_file.stem),
            "ratios": ratios,
            "overshoot_margin_pp": margin,
            "overshoot_excess_pp": overshoot_excess(scores, base),
            "over_margin": sum(x > margin for x in overshoot_excesses(scores, base)),
            "logged_worst": logged.get("worst"),
        }
        rows.append(record)
        logged_text = "-" if logged.get("worst") is None else f"{logged['worst']:.4f}"
        print(
            f"  {record['decisions']:>9,}  S {ratios['worst']:.4f} (logged {logged_text})"
            f"  mean {ratios['best classical']:.3f}  excess {record['overshoot_excess_pp']:+.2f} pp"
            f"  over {record['over_margin']}",
            flush=True,
        )
    kept = min(rows, key=selection_key) if rows else None
    return {"folder": str(folder), "models": rows, "kept": kept, "deploy": deploy or None}


def export_seed(folder: Path, out: Path, command: str, deploy: dict | None) -> Path:
    """Write the model that ``folder``'s re-selection (:func:`result_file`) keeps as the model
    folder ``out``, with ``deploy`` as its config.json's ``deploy``."""
    from agents.residual.config import save_config
    from agents.residual.modelfile import describe, file_entry

    result = json.loads(result_file(folder, deploy).read_text(encoding="utf-8"))
    kept = {k: result["kept"][k] for k in ("decisions", "ratios")}
    kept.update({k: result["kept"][k] for k in ("overshoot_margin_pp", "overshoot_excess_pp")})
    source = folder / "evaluated" / f"{kept['decisions']}.zip"
    record = read_record(source)
    data = load_config(folder)
    config = data.pop("config")
    for key in ("residual", "signature"):
        data.pop(key, None)
    data["options"] = {
        **data.get("options", {}),
        "selection_mean_target": result["mean_target"],
        "selection_overshoot_margin": result["margin_pp"],
    }
    if deploy:
        data["deploy"] = dict(deploy)
    data.update(
        files={"model.zip": file_entry(record)},
        model=describe(record),
        selected=kept,
        reselected={
            "from": str(source),
            "rule": "Eq. RL5'' (docs/residual.md), replayed on the run's validated models",
            "command": command,
        },
    )
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, out / "model.zip.tmp")
    (out / "model.zip.tmp").replace(out / "model.zip")
    save_config(out, config, data)
    return out


def score_seed(folder: Path, suite_name: str, seed: int, source: dict) -> dict:
    """``benchmarks/seeds.py``'s ``result.json`` of an exported model folder on ``suite_name``."""
    from agents.residual.seeds import score_folder

    fields = {k: source.get(k) for k in ("base", "validation_suite", "train_wall_time_s")}
    fields.update(seed=seed, logdir=source.get("logdir"), num_timesteps=source.get("num_timesteps"))
    return {**score_folder(folder, suite_name, **fields), "status": "finished"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="benchmarks/seeds.py output folders")
    parser.add_argument("--margin", type=float, default=1.0, help="PP of Eq. RL5″ (default 1)")
    parser.add_argument("--mean-target", type=float, default=0.8, help="m of Eq. RL5′")
    parser.add_argument("--seeds", type=int, nargs="*", help="only these seeds")
    parser.add_argument(
        "--decisions",
        type=int,
        nargs="+",
        help="score only the validated models at these decisions (a check, not a re-selection; "
        "not with --export)",
    )
    parser.add_argument(
        "--validation-reference",
        metavar="FILE",
        help="the classical controllers' scores on the validation suite: read if it exists, "
        "else computed and written there (default DIR/validation_reference.json, the run's "
        "own; give another file when the suite has changed since the run)",
    )
    parser.add_argument(
        "--deploy-hold-change-anchor",
        choices=HOLD_CHANGE_ANCHORS,
        help="score the models with Eq. RL8's band centred so at inference (config.json's "
        "deploy; default: as trained)",
    )
    parser.add_argument("--export", metavar="OUT", help="write the kept models as OUT/seed-<s>")
    parser.add_argument("--score", metavar="SUITE", help="with --export: score them on SUITE")
    args = parser.parse_args()
    if args.score and not args.export:
        parser.error("--score needs --export")
    if args.decisions and args.export:
        parser.error("--decisions scores a few models; --export takes a full re-selection")
    deploy = deploy_of({"deploy_hold_change_anchor": args.deploy_hold_change_anchor})
    import torch

    torch.set_num_threads(1)  # small-batch inference; as train.py (README, "Threads")
    if args.export:
        command = "python " + " ".join(sys.argv)
        for run in map(Path, args.runs):
            out = Path(args.export)
            out.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(run / "reference.json", out / "reference.json")
            for folder in sorted(run.glob("seed-*"), key=lambda p: int(p.name.split("-")[1])):
                seed = int(folder.name.split("-")[1])
                if args.seeds and seed not in args.seeds:
                    continue
                target = export_seed(folder, out / folder.name, command, deploy)
                print(f"{target}: {load_config(target)['model']}", flush=True)
                if args.score:
                    source = json.loads((folder / "result.json").read_text(encoding="utf-8"))
                    result = score_seed(target, args.score, seed, source)
                    write_json(target / "result.json", result)
                    print(f"  {args.score}: mean IAE {result['mean_iae']:.5f} N m s", flush=True)
        return
    try:
        check_overshoot_margin(args.margin, "--margin")
        check_mean_target(args.mean_target, "--mean-target")
    except ValueError as error:
        parser.error(str(error))
    for run in map(Path, args.runs):
        folders = sorted(run.glob("seed-*"), key=lambda p: int(p.name.split("-")[1]))
        if args.seeds:
            folders = [f for f in folders if int(f.name.split("-")[1]) in args.seeds]
        if not folders:
            parser.error(f"{run}: no seed-<s> folders")
        for folder in folders:
            start = time.perf_counter()
            print(f"{folder}", flush=True)
            if not any(folder.glob("evaluated/*.zip")):
                parser.error(f"{folder}: no evaluated/*.zip to replay selection on")
            reference = Path(args.validation_reference or run / "validation_reference.json")
            try:
                result = reselect_seed(
                    folder, args.margin, args.mean_target, reference, deploy, args.decisions
                )
            except ValueError as error:
                if str(error).startswith("--decisions"):
                    parser.error(str(error))
                if "written for other families" not in str(error):
                    raise
                parser.error(f"{error}; give --validation-reference a new file for this suite")
            kept = result["kept"]
            drift = max(
                (
                    abs(m["ratios"]["worst"] - m["logged_worst"])
                    for m in result["models"]
                    if m["logged_worst"] is not None
                ),
                default=math.nan,
            )
            print(
                f"  kept {kept['decisions']:,} (S {kept['ratios']['worst']:.4f}, excess "
                f"{kept['overshoot_excess_pp']:+.2f} pp); largest |S - logged S| {drift:.2e}; "
                f"{time.perf_counter() - start:.0f} s",
                flush=True,
            )
            result.update(margin_pp=args.margin, mean_target=args.mean_target)
            result_path = result_file(folder, deploy, args.decisions)
            write_json(result_path, json.loads(json.dumps(result)))


if __name__ == "__main__":
    main()
