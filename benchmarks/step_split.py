"""Where a policy's IAE on the step families comes from: |tau - r| integrated in windows of time
since the reference last moved (0-2 ms, 2-10 ms, 10-50 ms, after 50 ms), summed over the
`step` and `step-reversal` cases of the selection suite ``validation-envelope`` (never
``test``), against ``arc``. A diagnostic for docs/envelope.md ("The overshoot probes").

    python benchmarks/step_split.py MODEL [MODEL ...]     # about 1 min per model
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

SUITE = "validation-envelope"
FAMILIES = ("step", "step-reversal")
EDGES = (0.0, 0.002, 0.01, 0.05, np.inf)
"""Window edges [s] of the time since the reference last changed."""


def split_iae(episode, control_period: float) -> np.ndarray:
    """|tau - r| integrated in each window of :data:`EDGES` by the rectangle rule (as the training
    engine's IAE; the evaluator's trapezoid differs by half a sample at each window's ends)."""
    r, t = episode.torque_ref, episode.time
    error = np.abs(episode.torque - r)
    moved = np.full(t.size, -np.inf)
    for k in np.flatnonzero(np.diff(r) != 0) + 1:
        moved[k:] = t[k]
    since = t - moved
    return np.array(
        [
            error[(since >= low) & (since < high)].sum() * control_period
            for low, high in zip(EDGES[:-1], EDGES[1:], strict=True)
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="model folders (or model files in them)")
    args = parser.parse_args()
    policies = {"arc": make_controller("arc"), **{m: load_policy(m) for m in args.models}}
    totals = {label: np.zeros(len(EDGES) - 1) for label in policies}
    control_period = CONTROL_PERIOD
    for case in (c for c in suite(SUITE) if c.family in FAMILIES):
        result = run_case(case, policies, control_period)
        for label, episodes in result.episodes.items():
            for episode in episodes:
                totals[label] += split_iae(episode, control_period)
    print(f"{SUITE}, families {FAMILIES}: |e| [mNm s] by time since the last move {EDGES} s")
    for label, total in totals.items():
        ratios = total / totals["arc"]
        print(
            f"{label}: "
            + "  ".join(f"{1e3 * x:.2f} ({q:.3f}x)" for x, q in zip(total, ratios, strict=True))
            + f"  all {1e3 * total.sum():.2f} ({total.sum() / totals['arc'].sum():.3f}x)"
        )


if __name__ == "__main__":
    main()
