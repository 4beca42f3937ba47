"""Score a trained model folder on a suite, as ``benchmarks/seeds.py`` scores each seed, and
compare its ratios with a five-seed aggregate (the README's "fresh clone" check).

    python benchmarks/score_model.py models/residual --suite test \\
        --compare docs/results/seeds-arc-train-py-s-defaults-eq-rl5-re-selection-8m-decisions.json
    python benchmarks/score_model.py DIR/seed-0 --seed 0 --logdir DIR/runs/seed-0 --write

``--write`` writes ``FOLDER/result.json`` (atomically) in the format ``benchmarks/seeds.py
--aggregate-only`` reads, so a seed trained by ``python train.py`` joins a five-seed aggregate;
``--logdir`` names its TensorBoard folder (the parent of the run's ``ppo-*`` folder), from which
the aggregate reads its learning curve (without it the seed has none).
Each ratio is the model's IAE over the aggregate's best classical IAE of the family (its
``rows``); the mean row divides the mean IAE over all cases.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.evaluation.suites import SUITES  # noqa: E402
from agents.residual.seeds import MEAN, score_folder  # noqa: E402
from dvsa_gym.files import write_json  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="a model folder (config.json, model.zip)")
    parser.add_argument("--suite", default="test", choices=list(SUITES))
    parser.add_argument("--seed", type=int, default=None, help="the training seed, for --write")
    parser.add_argument("--write", action="store_true", help="write FOLDER/result.json")
    parser.add_argument(
        "--logdir", type=Path, help="the run's TensorBoard folder, recorded for its learning curve"
    )
    parser.add_argument("--compare", type=Path, help="a seeds aggregate .json (docs/results/)")
    args = parser.parse_args()
    if not (args.folder / "config.json").is_file():
        parser.error(f"{args.folder}: no config.json (not a model folder)")
    aggregate = None
    if args.compare is not None:
        try:
            aggregate = json.loads(args.compare.read_text(encoding="utf-8"))
            rows = aggregate["rows"]
        except (OSError, ValueError, KeyError) as error:
            parser.error(f"--compare {args.compare}: not a seeds aggregate ({error})")
        if aggregate.get("suite") != args.suite:
            parser.error(f"--compare {args.compare} is on suite {aggregate.get('suite')!r}, "
                         f"not {args.suite!r}")  # fmt: skip
    import torch

    torch.set_num_threads(1)  # small-batch inference (README, "Threads")
    config = json.loads((args.folder / "config.json").read_text(encoding="utf-8"))
    options = config.get("options", {})
    result = score_folder(
        args.folder.resolve(),
        args.suite,
        seed=options.get("seed") if args.seed is None else args.seed,
        base=options.get("base"),
        validation_suite=options.get("validation_suite"),
        train_wall_time_s=config.get("wall_time_s"),
        num_timesteps=config.get("num_timesteps"),
        **({} if args.logdir is None else {"logdir": str(args.logdir.resolve())}),
    )
    if args.write:
        write_json(args.folder / "result.json", result)
    print(f"{args.folder}: kept {json.dumps(result['selected'])}")
    print(f"mean IAE on {args.suite!r}: {result['mean_iae']:.6f} N m s")
    if aggregate is not None:
        print(f"{'family':22s} {'model':>8s} {'min':>8s} {'max':>8s} inside the seeds")
        for row in rows:
            family = row["family"]
            iae = result["mean_iae"] if family == MEAN else result["family_iae"][family]
            ratio = iae / row["best_classical_iae"]
            seeds = list(row["ratios"].values())
            inside = min(seeds) <= ratio <= max(seeds)
            print(f"{family:22s} {ratio:8.4f} {min(seeds):8.4f} {max(seeds):8.4f} {inside}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
