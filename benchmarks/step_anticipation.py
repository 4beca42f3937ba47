"""The step probe of docs/envelope.md: where a residual's step IAE goes, before and after the
reference steps, beside its base controller alone, on the ideal-sensor step cases of the
selection suite ``validation-envelope`` (never ``test``). A diagnostic, not a result.

    python benchmarks/step_anticipation.py                 # the shipped model, ~1 min
    python benchmarks/step_anticipation.py --model DIR     # another model folder

Prints, per case and policy, the IAE [mNm s] before the step (0-50 ms: the reference is 0, so
any error there is torque the policy built early), in the 10 ms after it, and in all.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agents import make_controller
from agents.evaluation import run_case, trapezoid
from agents.evaluation.suites import suite
from agents.residual import load_policy

MODEL = Path(__file__).resolve().parents[1] / "models" / "residual"
STEP_TIME = 0.05
"""When the ``val-step-*`` references step [s] (agents/evaluation/sealed.py, ``level_steps``)."""
WINDOWS = {"before": (0.0, STEP_TIME), "10 ms after": (STEP_TIME, STEP_TIME + 0.01)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default=str(MODEL), help=f"model folder (default {MODEL})")
    policy = load_policy(parser.parse_args().model)
    base = policy.config.base if policy.config.base != "none" else "arc"
    cases = [c for c in suite("validation-envelope") if c.family == "step"]
    for case in (c for c in cases if c.nonidealities == "ideal"):
        result = run_case(case, {base: make_controller(base), "residual": policy})
        for label, episodes in result.episodes.items():
            e = episodes[0]
            error = 1e3 * np.abs(e.torque - e.torque_ref)

            def iae(start: float, end: float, e=e, error=error) -> float:
                inside = (e.time >= start) & (e.time <= end)
                return trapezoid(e.time[inside], error[inside])

            parts = ", ".join(f"{name} {iae(*window):.2f}" for name, window in WINDOWS.items())
            print(f"{case.name:22s} {label:9s} IAE [mNm s]: {parts}, all {iae(0, e.time[-1]):.2f}")


if __name__ == "__main__":
    main()
