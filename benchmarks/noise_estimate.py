"""Eq. (RL9) on exact sensors: how far the motion itself moves the noise estimate (docs/residual.md,
Eq. RL9). Runs ``arc`` alone on the step cases of the selection suite ``validation-envelope``
(never ``test``) with ideal sensors, where the reading is the true deflection, and prints the
third difference e of Eq. (RL9) and the observation entry (sigma_hat / 2 urad) it gives.

    python benchmarks/noise_estimate.py      # ~10 s
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents import make_controller  # noqa: E402
from agents.evaluation.runner import CONTROL_PERIOD, run_case  # noqa: E402
from agents.evaluation.suites import suite  # noqa: E402
from agents.residual.features import NOISE_UNIT, NoiseEstimate  # noqa: E402
from dvsa_gym.observation import ObservationLayout  # noqa: E402
from dvsa_gym.params import DVSAParams  # noqa: E402


def main() -> None:
    stiffness = np.asarray(DVSAParams().level_stiffness)
    layout = ObservationLayout()
    for case in suite("validation-envelope"):
        if case.family != "step" or not case.name.endswith("[ideal]"):
            continue
        episode = run_case(case, {"arc": make_controller("arc")}).episodes["arc"][0]
        # exact sensors: the torque reading is K of the level times the true deflection
        deflection = episode.torque / stiffness[episode.stiffness_level.astype(int)]
        e = np.abs(np.diff(deflection, n=3))
        estimate = NoiseEstimate(1, CONTROL_PERIOD, layout.deflection)
        obs = np.zeros((1, layout.size))
        entry = []
        for z in deflection:
            obs[0, layout.deflection] = z
            estimate.update(obs)
            entry.append(estimate.value[0])
        entry = np.asarray(entry)
        print(
            f"{case.name:22s} |e| max {e.max():.2e} rad ({e.max() / NOISE_UNIT:.1f} x 2 urad), "
            f"median {np.median(e):.1e}; entry max {entry.max():.2f}, "
            f"median {np.median(entry):.3f}, share of periods over 0.1 {np.mean(entry > 0.1):.1%}"
        )


if __name__ == "__main__":
    main()
