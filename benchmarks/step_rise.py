"""Where ``arc``'s error on a step sits, and how much of the motor's torque its rise uses: a
diagnostic of docs/envelope.md ("Where the residual stands on it"), on the selection suite
``validation-envelope`` (never ``test``).

    python benchmarks/step_rise.py            # arc alone (~1 min)
    python benchmarks/step_rise.py --policy models/residual   # and a trained residual

For every nominal-plant case of the ``step`` family (realistic and ideal sensors), per window of
time since the step (the rest before it, 0-2, 2-10, 10-50 ms, then to the end): |tau - r|
summed over the case's episodes (the rectangle rule of the training engine) [mNm s], the mean
and the largest |u| / tau_max of the motor torque in the window, and the share of its periods
at the torque limit (|u| >= 0.999 tau_max). A rise that keeps |u| well under tau_max is set by
the controller (its prefilter and gains), not by the motor. Last, per policy, the family's IAE
per window and in all, as a share of ``arc``'s.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents import make_controller  # noqa: E402
from agents.evaluation.runner import CONTROL_PERIOD, run_case  # noqa: E402
from agents.evaluation.suites import suite  # noqa: E402
from agents.residual import load_policy  # noqa: E402
from dvsa_gym.params import DVSAParams  # noqa: E402

SUITE = "validation-envelope"
WINDOWS_MS = (-np.inf, 0.0, 2.0, 10.0, 50.0, np.inf)
"""Edges of the windows of time since the step [ms]; the first is the rest before it (from
sample 1, as the training engine's rectangle rule)."""


def step_index(torque_ref: np.ndarray) -> int:
    """The first sample after the reference's step (its largest jump)."""
    return int(np.argmax(np.abs(np.diff(torque_ref)))) + 1


def windows(episode, limit: float) -> list[tuple[float, float, float, float]]:
    """(IAE [N m s], mean |u| / tau_max, max |u| / tau_max, share at the limit) per window of
    :data:`WINDOWS_MS` after the step of ``episode``."""
    start = step_index(episode.torque_ref)
    error = np.abs(episode.torque - episode.torque_ref)
    command = np.abs(episode.motor_torque) / limit
    rows = []
    for low, high in zip(WINDOWS_MS[:-1], WINDOWS_MS[1:], strict=True):
        a = 1 if np.isinf(low) else start + round(low * 1e-3 / CONTROL_PERIOD)
        b = len(error) if np.isinf(high) else start + round(high * 1e-3 / CONTROL_PERIOD)
        u = command[a:b]
        rows.append(
            (
                float(np.sum(error[a:b])) * CONTROL_PERIOD,
                float(np.mean(u)),
                float(np.max(u)),
                float(np.mean(u >= 0.999)),
            )
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", metavar="MODEL", help="also a residual model folder")
    args = parser.parse_args()
    limit = DVSAParams().motor_torque_limit
    policies = {"arc": make_controller("arc")}
    if args.policy is not None:
        policies["residual"] = load_policy(args.policy)
    pairs = zip(WINDOWS_MS[:-1], WINDOWS_MS[1:], strict=True)
    edges = ["before" if np.isinf(lo) else f"{lo:g}-{hi:g} ms" for lo, hi in pairs]
    print(f"{'case':22s} {'policy':9s} " + " | ".join(f"{e:>27s}" for e in edges))
    header = f"{'IAE':>7s} {'|u| mean':>8s} {'max':>4s} {'sat':>4s}"
    print(f"{'':22s} {'':9s} " + " | ".join(header for _ in edges))
    totals = {name: np.zeros(len(edges)) for name in policies}
    for case in suite(SUITE):
        if case.family != "step" or case.plant_label != "nominal":
            continue
        result = run_case(case, policies)
        for name, episodes in result.episodes.items():
            per = np.array([windows(e, limit) for e in episodes])  # (episodes, windows, 4)
            iae = per[:, :, 0].sum(axis=0)
            totals[name] += iae
            mean_u, max_u = per[:, :, 1].mean(axis=0), per[:, :, 2].max(axis=0)
            saturated = per[:, :, 3].mean(axis=0)
            cells = [
                f"{1e3 * iae[w]:7.3f} {mean_u[w]:8.2f} {max_u[w]:4.2f} {saturated[w]:4.0%}"
                for w in range(len(edges))
            ]
            print(f"{case.name:22s} {name:9s} " + " | ".join(cells), flush=True)
    print("\nIAE summed over the family's episodes [mNm s], per window, and its share of arc's")
    whole = totals["arc"].sum()
    for name, total in totals.items():
        cells = " | ".join(f"{1e3 * x:7.3f} ({x / whole:5.1%})" for x in total)
        print(f"{name:9s} {cells} | all {1e3 * total.sum():7.3f} ({total.sum() / whole:.3f})")


if __name__ == "__main__":
    main()
