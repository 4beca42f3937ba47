"""ARC at 10 kHz: the sampled-loop stability margin and the adaptation rate's effect on noise.

    python benchmarks/arc_sampling.py          # about 1-2 min on 2 cores

Prints the numbers of docs/controllers.md, "ARC: sampling":

1. **Margin.** The e_2 loop gain (k_2 and k_s,max of Eqs. C12, C14) multiplied by g, 1 Nm step
   from rest, ideal plant with the hardware's one-period actuation delay, on the nominal plant
   and on the smallest theta_0 of the projection box (J_m x 0.6). A run is stable when the
   error over the last 20 ms of 0.15 s is below 5 % of the step. The table gives the largest
   stable g of the grid; the analytic kappa = (k_2 + k_s,max) T / theta_0 and the damping of
   z^2 - z + kappa (Eq. C15) are printed beside it.
2. **Noise.** Realistic sensors and friction, nominal plant, 1 Nm held for 1 s at every level,
   the adaptation rates Gamma (Eqs. C16, C17) scaled by s: RMS true-torque error over the last
   0.5 s, and the standard deviation of the disturbance estimate d^ over the same window.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from agents.classical.arc import ARC, ESTIMATES, ARCSettings, sampled_loop_damping
from agents.classical.rollout import simulate
from dvsa_gym.params import DVSAParams, NonIdealities
from dvsa_gym.simulator import Simulator

PARAMS = DVSAParams()
T = 1e-4
GAIN_FACTORS = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0)
ADAPTATION_SCALES = (0.0, 0.1, 1.0, 10.0)
LEVELS = np.arange(PARAMS.num_levels)


def controller(settings: ARCSettings | None = None, gain_factor: float = 1.0) -> ARC:
    c = ARC.from_gains(PARAMS, T, settings=settings)
    c._tables["k2"] = c._tables["k2"] * gain_factor
    c.robust_gain_max *= gain_factor
    return c


def margin() -> None:
    delayed = dataclasses.replace(NonIdealities.ideal(), actuation_delay=True)
    plants = {"nominal": PARAMS, "J_m x 0.6": PARAMS.replace(motor_inertia=0.6 * 5.25e-6)}
    steps = 1500
    tail = slice(steps - 200, steps)
    print("1. margin: largest stable e_2-loop gain factor g (grid", GAIN_FACTORS, ")")
    print("| plant | level | largest stable g | tail error at g = 1 [%] |")
    print("|---|---|---|---|")
    for label, plant in plants.items():
        stable_up_to = np.zeros(LEVELS.size)
        tail_at_one = np.zeros(LEVELS.size)
        for g in GAIN_FACTORS:
            c = controller(gain_factor=g)
            sim = Simulator(plant, delayed, T, num_envs=LEVELS.size)
            traj = simulate(c, sim, 1.0, steps, initial_level=LEVELS)
            error = np.max(np.abs(traj.torque[tail] - 1.0), axis=0)
            ok = np.isfinite(error) & (error < 0.05)
            stable_up_to = np.where(ok & (stable_up_to == g_prev(g)), g, stable_up_to)
            if g == 1.0:
                tail_at_one = error
        for level in LEVELS:
            print(
                f"| {label} | {level} | {stable_up_to[level]:g} | {100 * tail_at_one[level]:.3f} |"
            )
    c = controller()
    theta_0 = PARAMS.gear_ratio * PARAMS.motor_inertia
    for level, g in enumerate(c.level_gains):
        k = g.k2 + c.robust_gain_max
        for label, th0 in (("nominal", theta_0), ("J_m x 0.6", 0.6 * theta_0)):
            kappa = k * T / th0
            print(
                f"level {level} {label}: k_2 + k_s,max = {k:.4f} Nm s/rad, kappa = {kappa:.3f}, "
                f"damping {sampled_loop_damping(kappa):.2f}"
            )


def g_prev(g: float) -> float:
    """The grid value before g (0 before the first): a level counts as stable up to g only if
    it was stable at every smaller factor."""
    i = GAIN_FACTORS.index(g)
    return 0.0 if i == 0 else GAIN_FACTORS[i - 1]


def noise() -> None:
    steps = 10000
    window = slice(steps // 2, steps)
    d = ESTIMATES.index("disturbance")
    print("\n2. noise: realistic, nominal plant, 1 Nm held; last 0.5 s of 1 s")
    print("| adaptation scale s | level | RMS torque error [mNm] | std d^ [mNm] | mean d^ [mNm] |")
    print("|---|---|---|---|---|")
    for scale in ADAPTATION_SCALES:
        c = controller(ARCSettings(adaptation_scale=scale))
        history = []
        law = c._law

        def logged(signals, law=law, c=c, history=history):
            u = law(signals)
            history.append(c.estimates[:, d].copy())
            return u

        c._law = logged
        sim = Simulator(PARAMS, NonIdealities.realistic(), T, num_envs=LEVELS.size)
        traj = simulate(c, sim, 1.0, steps, initial_level=LEVELS, rng=np.random.default_rng(0))
        est = np.array(history)[window]
        rms = np.sqrt(np.mean((traj.torque[window] - 1.0) ** 2, axis=0))
        for level in LEVELS:
            print(
                f"| {scale:g} | {level} | {1e3 * rms[level]:.2f} | "
                f"{1e3 * est[:, level].std():.3f} | {1e3 * est[:, level].mean():.3f} |"
            )


if __name__ == "__main__":
    margin()
    noise()
