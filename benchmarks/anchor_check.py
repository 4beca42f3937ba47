"""Eq. (RL8′) at inference: a trained model with each centre of Eq. (RL8)'s band
(``hold_change_anchor``), against ``arc``, on every case of the selection suite
``validation-envelope`` (never ``test``); a diagnostic of docs/envelope.md ("A reversal carries
the hold's residual"). The model was trained with its own anchor, so the other anchors are what
the same policy does under a different shaper, not what training with them would give.

    python benchmarks/anchor_check.py models/residual     # about 17 min on this machine

Prints, per family, the mean and the largest of the per-case ratios IAE / IAE(arc) (each
case's IAE summed over its seeds) for each anchor, and the mean over every case. Torch runs on
one thread (README, "Speed").
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # agents, dvsa_gym

from agents import make_controller  # noqa: E402
from agents.evaluation.runner import CONTROL_PERIOD, run_case  # noqa: E402
from agents.evaluation.suites import suite  # noqa: E402
from agents.residual import load_policy  # noqa: E402
from agents.residual.config import HOLD_CHANGE_ANCHORS  # noqa: E402
from agents.residual.policy import ResidualPolicy  # noqa: E402

SUITE = "validation-envelope"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="a model folder (train.py's out) or its model.zip")
    args = parser.parse_args()
    torch.set_num_threads(1)
    trained = load_policy(args.model)
    policies = {"arc": make_controller("arc")}
    for anchor in HOLD_CHANGE_ANCHORS:
        config = dataclasses.replace(trained.config, hold_change_anchor=anchor)
        policies[anchor] = ResidualPolicy(
            model=trained.model, config=config, params=trained.params, layout=trained.layout,
            name=anchor,
        )  # fmt: skip
    iae: dict[str, dict[str, list[float]]] = {}
    start = time.time()
    for case in suite(SUITE):
        result = run_case(case, policies, CONTROL_PERIOD)
        for label, episodes in result.episodes.items():
            total = sum(np.abs(e.torque - e.torque_ref).sum() * CONTROL_PERIOD for e in episodes)
            iae.setdefault(case.family, {}).setdefault(label, []).append(total)
    print(f"{SUITE}, {args.model} (trained with {trained.config.hold_change_anchor!r}): "
          f"IAE / IAE(arc) per case, {time.time() - start:.0f} s")  # fmt: skip
    every = {label: [] for label in policies}
    for family, rows in iae.items():
        base = np.array(rows["arc"])
        line = f"{family:22s}"
        for label in HOLD_CHANGE_ANCHORS:
            ratio = np.array(rows[label]) / base
            every[label] += ratio.tolist()
            line += f"  {label}: {ratio.mean():.3f} (max {ratio.max():.3f})"
        print(line)
    print("mean over every case: " + ", ".join(
        f"{label} {np.mean(every[label]):.4f}" for label in HOLD_CHANGE_ANCHORS
    ))  # fmt: skip


if __name__ == "__main__":
    main()
