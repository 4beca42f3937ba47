"""Wall time of one model validation, the work that dominates a default ``python train.py``
(16 validations per run; docs/envelope.md, "The suites").

    python benchmarks/validation_speed.py                       # models/residual, its suite
    python benchmarks/validation_speed.py models/residual --suite validation-envelope

It builds :class:`agents.residual.validation.FamilyValidator` as training does (with the
overshoot), runs it once to compile, then times the folder's model and the base alone on the
whole suite, and the base alone on two of the suite's engines by themselves (the largest and
the smallest): an engine's cost per control period hardly depends on its rows. To compare with
another commit, copy this file into a ``git worktree`` of it and run it there (older trees have
no ``FamilyValidator.batch_sizes``: the script then prints no engine sizes); ``--json PATH``
writes the scores (every family's IAE and every step segment's overshoot, model and base), so
that two trees' scores can be compared number by number.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.evaluation.suites import SUITES, suite  # noqa: E402
from agents.residual.config import load_config  # noqa: E402
from agents.residual.modelfile import load_model_file  # noqa: E402
from agents.residual.policy import model_actor  # noqa: E402
from agents.residual.run import validation_suite_of  # noqa: E402
from agents.residual.validation import FamilyValidator, zero_actor  # noqa: E402


def timed(run) -> float:
    """Seconds of one call of ``run``."""
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", nargs="?", type=Path, default=ROOT / "models" / "residual")
    parser.add_argument("--suite", choices=list(SUITES), help="default: the model's own")
    parser.add_argument("--json", type=Path, help="also write the scores there (atomically)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)  # as train.py (README, "Threads")
    data = load_config(args.folder)
    config = data["config"]
    cases = suite(args.suite or validation_suite_of(data.get("options", {})))
    validator = FamilyValidator(config, cases, overshoot=True)
    actor = model_actor(load_model_file(args.folder / "model.zip", config).policy)
    validator.run(zero_actor)  # compile the kernels
    print(f"suite: {len(cases)} cases; engines: {getattr(validator, 'batch_sizes', '?')}")
    scores = {}
    for name, run in (("model", lambda: validator.run(actor)), ("base", validator.run_base)):
        start = time.perf_counter()
        scores[name] = dataclasses.asdict(run())
        print(f"{'the model' if name == 'model' else 'the base alone'}, whole suite: "
              f"{time.perf_counter() - start:.1f} s")  # fmt: skip
    if args.json is not None:
        from dvsa_gym.files import write_json

        write_json(args.json, scores)
    by_preset: dict[str, list] = {}
    for case in cases:
        by_preset.setdefault((case.nonidealities, case.plant), []).append(case)
    groups = sorted(by_preset.values(), key=lambda c: sum(len(x.seeds) for x in c))
    for group in (groups[-1], groups[0]):
        rows = sum(len(case.seeds) for case in group)
        part = FamilyValidator(config, group, overshoot=True)
        part.run(zero_actor)
        print(f"the base alone, {rows} rows ({group[0].nonidealities}): "
              f"{timed(part.run_base):.1f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
