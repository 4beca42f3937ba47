"""Residual / ``arc`` IAE case by case on the selection suite ``validation-envelope`` (never
``test``), with inference-only variants of the shapers: a diagnostic of docs/envelope.md
("Where the residual stands on it", the step-like families case by case).

    python benchmarks/step_cases.py models/residual                    # as trained (~3 min)
    python benchmarks/step_cases.py models/residual --hold-window 100  # RL8 over the whole hold
    python benchmarks/step_cases.py models/residual --settled-lowpass 0.05
    python benchmarks/step_cases.py models/residual --split   # also by time since the move
    python benchmarks/step_cases.py models/residual --quiet-levels 0 1 2  # residual at level 3 only
    python benchmarks/step_cases.py models/residual --settled-band 0.005
    python benchmarks/step_cases.py models/residual --exact-hold 0.5
    python benchmarks/step_cases.py models/residual --bumpless-start

Prints the ratio of mean IAEs (rectangle rule, as the training engine's) for every case of the
step-like families, then per family over all of the suite's families. The variants change the
model's shapers at evaluation only, so they say what a shaper would do to this policy, not what
a policy trained with it would learn. ``--split`` adds, per step-like case, |tau - r| summed over
the case's episodes in the windows of time since the last move of ``benchmarks/step_split.py``
(``split_iae``; samples before the first move are in no window), ``arc``'s and the ratio.


- ``--hold-window T``: Eq. (RL8)'s window T_c [s] instead of ``HOLD_CHANGE_WINDOW``;
- ``--settled-lowpass alpha``: in holds past the RL8 window, a_applied is low-passed,
  a_k = a_{k-1} + alpha (a_shaped - a_{k-1}).
- ``--settled-band tau``: past the RL8 window, the band of Eq. (RL8) holds on the slow part of
  a_applied only: a_applied = a + clip(m, anchor +- C h) - m, m its low-pass with time
  constant tau [s], restarted where each hold begins.
- ``--quiet-levels L ...``: a_applied is 0 while the measured level is one of these (what the
  residual at those levels is worth, family by family).
- ``--bumpless-start``: the model's shapers with Eq. (RL14) on (``ResidualConfig.bumpless_start``:
  a_applied is 0 until the observed reference first moves from 0 Nm in the episode).
- ``--exact-hold SIGMA``: Eq. (RL8)'s band for the whole hold in rows whose measured deflection
  noise (Eq. RL9, in units of 2 urad) is under SIGMA: exact sensors read about 0, the
  realistic ones about 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from step_split import EDGES, split_iae  # noqa: E402  (benchmarks/ is on sys.path)

import agents.residual.shaping as shaping  # noqa: E402
from agents import make_controller  # noqa: E402
from agents.evaluation.runner import CONTROL_PERIOD, run_case  # noqa: E402
from agents.evaluation.suites import suite  # noqa: E402
from agents.residual import load_policy  # noqa: E402
from agents.residual.features import NoiseEstimate  # noqa: E402
from dvsa_gym.observation import ObservationLayout  # noqa: E402
from dvsa_gym.params import DVSAParams  # noqa: E402

SUITE = "validation-envelope"
STEP_LIKE = ("step", "step-reversal", "ramp", "randomized-40")


def low_pass_settled_holds(alpha: float) -> None:
    """Patch :class:`agents.residual.shaping.AppliedResidual` so that a_applied is low-passed
    with ``alpha`` per control period in holds past Eq. (RL8)'s window."""
    shaped = shaping.AppliedResidual.__call__

    def call(self, action, base, obs=None):
        previous = self.value.copy()
        value = shaped(self, action, base, obs)
        settled = self.held & (self._change_state["periods"] >= self._change_window)
        self.value = np.where(settled, previous + alpha * (value - previous), value)
        return self.value

    shaping.AppliedResidual.__call__ = call


def band_settled_mean(tau: float, control_period: float) -> None:
    """Patch :class:`agents.residual.shaping.AppliedResidual` so that Eq. (RL8)'s band holds for
    the whole hold, on the slow part of a_applied only: past the window, a_applied =
    a + clip(m, anchor +- C h) - m, with m the first-order low-pass (time constant ``tau``) of
    the value as trained, restarted at the value where each hold begins; the fast part a - m
    passes."""
    shaped = shaping.AppliedResidual.__call__
    alpha = control_period / tau

    def call(self, action, base, obs=None):
        value = shaped(self, action, base, obs)
        mean = getattr(self, "_band_mean", value)
        mean = np.where(self.held, mean + alpha * (value - mean), value)
        self._band_mean = mean
        change = self._change_state
        bound = self.config.hold_change_limit_per_nm * self.moves["height"]
        clipped = np.clip(mean, change["anchor"] - bound, change["anchor"] + bound)
        past = self.held & (change["periods"] >= self._change_window)
        self.value = np.where(past, value - mean + clipped, value)
        return self.value

    shaping.AppliedResidual.__call__ = call


def exact_sensor_holds(threshold: float, control_period: float, column: int) -> None:
    """Patch :class:`agents.residual.shaping.AppliedResidual` so that Eq. (RL8)'s band holds for
    the whole hold (not only its window) in rows whose measured deflection noise, Eq. (RL9)
    (:class:`agents.residual.features.NoiseEstimate` on observation column ``column``, in units
    of the realistic preset's 2 urad, after its first 5 readings), is under ``threshold``: where
    the sensors read exactly, the residual keeps the value it had when the hold began."""
    shaped = shaping.AppliedResidual.__call__
    reset = shaping.AppliedResidual.reset_rows

    def estimate(self, n: int) -> NoiseEstimate:
        noise = getattr(self, "_exact_noise", None)
        if noise is None or noise.value.shape[0] != n:
            noise = self._exact_noise = NoiseEstimate(n, control_period, column)
        return noise

    def reset_rows(self, mask=None):
        reset(self, mask)
        estimate(self, self.value.shape[0]).reset_rows(mask)

    def call(self, action, base, obs=None):
        value = shaped(self, action, base, obs)
        noise = estimate(self, value.shape[0])
        noise.update(obs)
        change = self._change_state
        bound = self.config.hold_change_limit_per_nm * self.moves["height"]
        clipped = np.clip(value, change["anchor"] - bound, change["anchor"] + bound)
        exact = self.held & (noise.value < threshold) & (noise.readings > 4)
        self.value = np.where(exact, clipped, value)
        return self.value

    shaping.AppliedResidual.__call__ = call
    shaping.AppliedResidual.reset_rows = reset_rows


def quiet_levels(levels: tuple[int, ...], column: int) -> None:
    """Patch :class:`agents.residual.shaping.AppliedResidual` so that a_applied is 0 wherever
    the measured stiffness level (observation column ``column``) is one of ``levels``: the
    base alone there, the residual elsewhere."""
    shaped = shaping.AppliedResidual.__call__
    quiet = np.asarray(levels, dtype=np.float64)

    def call(self, action, base, obs=None):
        value = shaped(self, action, base, obs)
        self.value = np.where(np.isin(obs[:, column], quiet), 0.0, value)
        return self.value

    shaping.AppliedResidual.__call__ = call


def mean_iae(episodes, control_period: float) -> float:
    """Mean over episodes of sum_k |tau_k - r_k| h, k >= 1 (the training engine's rectangle
    rule) [N m s]."""
    errors = [np.sum(np.abs(e.torque - e.torque_ref)[1:]) for e in episodes]
    return float(np.mean(errors)) * control_period


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="a model folder (config.json, model.zip)")
    parser.add_argument("--hold-window", type=float, metavar="T", help="Eq. RL8's T_c [s]")
    parser.add_argument("--settled-lowpass", type=float, metavar="ALPHA")
    parser.add_argument("--settled-band", type=float, metavar="TAU", help="RL8 on m [s]")
    parser.add_argument("--split", action="store_true", help="also by time since the move")
    parser.add_argument(
        "--quiet-levels", type=int, nargs="+", metavar="L", help="a_applied = 0 at these levels"
    )
    parser.add_argument(
        "--exact-hold",
        type=float,
        metavar="SIGMA",
        help="RL8's band for the whole hold where the measured noise (Eq. RL9) is under SIGMA",
    )
    parser.add_argument(
        "--bumpless-start", action="store_true", help="a_applied = 0 until the first move"
    )
    args = parser.parse_args()
    if args.hold_window is not None:
        if not args.hold_window > 0:
            parser.error(f"--hold-window must be > 0 s, got {args.hold_window}")
        shaping.HOLD_CHANGE_WINDOW = args.hold_window
    if args.settled_lowpass is not None:
        if not 0 < args.settled_lowpass <= 1:
            parser.error(f"--settled-lowpass must be in (0, 1], got {args.settled_lowpass}")
        low_pass_settled_holds(args.settled_lowpass)
    if args.settled_band is not None:
        if not args.settled_band >= CONTROL_PERIOD:
            parser.error(f"--settled-band must be >= {CONTROL_PERIOD} s, got {args.settled_band}")
        band_settled_mean(args.settled_band, CONTROL_PERIOD)
    if args.quiet_levels is not None:
        top = DVSAParams().num_levels - 1
        if not all(0 <= level <= top for level in args.quiet_levels):
            parser.error(f"--quiet-levels must be levels in [0, {top}], got {args.quiet_levels}")
        quiet_levels(tuple(args.quiet_levels), ObservationLayout().stiffness_level)
    if args.exact_hold is not None:
        if not args.exact_hold > 0:
            parser.error(f"--exact-hold must be > 0, got {args.exact_hold}")
        exact_sensor_holds(args.exact_hold, CONTROL_PERIOD, ObservationLayout().deflection)
    residual = load_policy(args.model)
    if args.bumpless_start:  # Eq. (RL14) on a model trained without it
        residual.config = dataclasses.replace(residual.config, bumpless_start=True)
        residual.reset(1)
    policies = {"arc": make_controller("arc"), "residual": residual}
    families: dict[str, list[tuple[float, float]]] = {}
    for case in suite(SUITE):
        episodes = run_case(case, policies).episodes
        iae = {name: mean_iae(episodes[name], CONTROL_PERIOD) for name in policies}
        families.setdefault(case.family, []).append((iae["residual"], iae["arc"]))
        if case.family not in STEP_LIKE:
            continue
        print(
            f"{case.family:14s} {case.name:44s} arc {iae['arc'] * 1e3:7.3f} mNm s, "
            f"residual / arc {iae['residual'] / iae['arc']:.3f}"
        )
        if args.split:
            windows = {
                name: np.sum([split_iae(e, CONTROL_PERIOD) for e in episodes[name]], axis=0)
                for name in policies
            }
            arc = " ".join(f"{x * 1e3:6.2f}" for x in windows["arc"])
            ratio = " ".join(f"{x:6.3f}" for x in windows["residual"] / windows["arc"])
            print(f"    windows {EDGES} s: arc [mNm s] {arc}; residual / arc {ratio}")
    print(f"\nper family (ratio of mean IAEs over the cases of {SUITE}):")
    for family, pairs in families.items():
        ours, theirs = np.mean(pairs, axis=0)
        print(f"  {family:20s} {ours / theirs:.3f}")


if __name__ == "__main__":
    main()
