"""Checkpoint noise and the checkpoint-average probe of docs/envelope.md ("Checkpoint noise is
larger than the miss"), on a finished five-seed folder and its selection suite only
(``validation-envelope``, never ``test``).

    python benchmarks/checkpoint_average.py models/seeds-hc2e-3-8m            # ~20 min
    python benchmarks/checkpoint_average.py models/seeds-hc2e-3-8m --logged   # ~10 s

``--logged`` prints, per step-like family, the range over seeds of the validation ratios that
training logged to TensorBoard (``validation/<family>_iae_ratio``) after ``--after`` decisions,
and the mean term at the first and last validation. Without it, for every ``DIR/seed-<s>``, the
weights of its last ``--last`` validated models (``evaluated/*.zip``) are averaged tensor by
tensor and the average is scored as training's selection scores a model (Eq. RL5″ with the
run's mean target, the overshoot excess against the 1 pp margin), next to the model the run
kept.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.classical import CONTROLLER_NAMES  # noqa: E402
from agents.evaluation.suites import suite  # noqa: E402
from agents.residual.config import load_config  # noqa: E402
from agents.residual.modelfile import load_model_file  # noqa: E402
from agents.residual.policy import model_actor  # noqa: E402
from agents.residual.run import validation_suite_of  # noqa: E402
from agents.residual.validation import (  # noqa: E402
    FamilyValidator,
    classical_scores,
    overshoot_excess,
    overshoot_excesses,
    selection_score,
)

STEP_LIKE = ("step", "step-reversal", "ramp", "randomized-40")
MARGIN_PP = 1.0


def logged(folder: Path, after: int) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values: dict[str, list[float]] = {family: [] for family in STEP_LIKE}
    first, last = [], []
    for run in sorted((folder / "runs").glob("seed-*/*")):
        events = EventAccumulator(str(run))
        events.Reload()
        for family in STEP_LIKE:
            scalars = events.Scalars(f"validation/{family}_iae_ratio")
            values[family] += [e.value for e in scalars if e.step > after]
        mean = events.Scalars("validation/best_classical_iae_ratio")
        first.append(mean[0].value)
        last.append(mean[-1].value)
    for family, seen in values.items():
        print(f"{family:14s} {min(seen):.3f}-{max(seen):.3f} over the validations after {after:,}")
    print(
        f"mean term: {min(first):.2f}-{max(first):.2f} at the first validation, "
        f"{min(last):.2f}-{max(last):.2f} at the last"
    )


def averaged(folder: Path, last: int) -> None:
    for seed_folder in sorted(folder.glob("seed-*")):
        data = load_config(seed_folder)
        config, options = data["config"], data.get("options", {})
        cases = suite(validation_suite_of(options))
        validator = FamilyValidator(config, cases, overshoot=True)
        classical = classical_scores(config, CONTROLLER_NAMES, None, cases)
        base = validator.run_base()
        files = sorted(seed_folder.glob("evaluated/*.zip"), key=lambda p: int(p.stem))[-last:]
        models = [load_model_file(f, config) for f in files]
        average = models[-1]
        states = [m.policy.state_dict() for m in models]
        average.policy.load_state_dict(
            {k: sum(s[k].double() for s in states).div(len(states)).float() for k in states[0]}
        )
        scores = validator.run(model_actor(average.policy))
        ratios = selection_score(scores, base, classical, options.get("selection_mean_target", 1.0))
        over = sum(x > MARGIN_PP for x in overshoot_excesses(scores, base))
        kept = data["selected"]["ratios"]
        step_like = max(ratios[f] for f in STEP_LIKE)
        kept_step_like = max(kept[f] for f in STEP_LIKE)
        print(
            f"{seed_folder.name}: average of {[int(f.stem) for f in files]}: "
            f"S {ratios['worst']:.3f} (kept {kept['worst']:.3f}), max step-like "
            f"{step_like:.3f} (kept {kept_step_like:.3f}), excess "
            f"{overshoot_excess(scores, base):+.2f} pp, {over} segments over {MARGIN_PP} pp",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="a benchmarks/seeds.py --out folder")
    parser.add_argument("--logged", action="store_true", help="only the logged ratios' ranges")
    parser.add_argument("--after", type=int, default=4_000_000, help="decisions (default 4M)")
    parser.add_argument("--last", type=int, default=4, help="validated models averaged")
    args = parser.parse_args()
    if args.last < 1:
        parser.error(f"--last must be >= 1, got {args.last}")
    if args.logged:
        logged(args.folder, args.after)
    else:
        averaged(args.folder, args.last)


if __name__ == "__main__":
    main()
