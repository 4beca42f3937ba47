"""The residual's action and its applied value, period by period, on one case of the selection
suite ``validation-envelope`` (never ``test``): a diagnostic of docs/envelope.md.

    python benchmarks/applied_trace.py "val-contact-step [ideal]" models/residual
    python benchmarks/applied_trace.py CASE MODEL --periods 60 --every 10

Prints, for the first seed of the case, the agent's action a, the applied a_applied of
Eq. (RL1) after the shapers (the rate limit of docs/residual.md among them), its change in the
period, and the measured and reference torque.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.evaluation import evaluate  # noqa: E402
from agents.evaluation.suites import suite  # noqa: E402
from agents.residual import load_policy  # noqa: E402
from agents.residual.policy import ResidualPolicy  # noqa: E402

SUITE = "validation-envelope"


class _Recorded(ResidualPolicy):
    """A loaded policy that keeps (a, a_applied, measured torque, reference) of row 0."""

    log: list

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        out = super().predict(observation, state, episode_start, deterministic)
        obs = np.asarray(observation, dtype=np.float64).reshape(-1, self.layout.size)
        self.log.append(
            (
                float(self._action[0]),
                float(self._applied.value[0]),
                float(obs[0, self.layout.torque]),
                float(obs[0, self.layout.torque_ref]),
            )
        )
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("case", help=f"a case name of {SUITE!r}")
    parser.add_argument("model", help="a model folder or model file")
    parser.add_argument("--periods", type=int, default=200, help="control periods printed")
    parser.add_argument("--every", type=int, default=5, help="print every k-th period")
    args = parser.parse_args()
    cases = [c for c in suite(SUITE) if c.name == args.case]
    if not cases:
        names = sorted({c.name for c in suite(SUITE)})
        raise SystemExit(f"unknown case {args.case!r} of {SUITE!r}; choose one of {names}")
    case = cases[0]
    case = dataclasses.replace(case, seeds=case.seeds[:1])
    policy = load_policy(args.model)
    policy.__class__ = _Recorded
    policy.log = []
    evaluate({"residual": policy}, [case], show_progress=False, keep={})
    log = np.array(policy.log)
    period_ms = 1e3 * policy.config.control_period
    limits = policy.config
    print(
        f"{args.case}, seed {case.seeds[0]}, {args.model}: residual scale "
        f"{limits.residual_scale}, hold rate limit per Nm {limits.hold_rate_limit_per_nm}"
    )
    print("   t [ms]        a   a_applied      change   torque [Nm]   reference [Nm]")
    previous = np.r_[0.0, log[:-1, 1]]
    for k in range(0, min(args.periods, len(log)), args.every):
        a, applied, torque, ref = log[k]
        print(
            f"{k * period_ms:9.1f} {a:+8.4f} {applied:+11.5f} {applied - previous[k]:+11.6f}"
            f" {torque:13.4f} {ref:16.4f}"
        )


if __name__ == "__main__":
    main()
