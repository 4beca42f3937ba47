"""Design the controller gains and write ``agents/classical/gains.json``: ``python -m
agents.classical.design``.

Procedure (docs/controllers.md, "Gain design"), reproducible from a seed:

1. Plants: the nominal parameters with ``NonIdealities.ideal()`` at the given control period
   ("step" plant); the same with the hardware's one-period actuation delay ("step" plant: a
   design that only the ideal model keeps stable is of no use); the delayed plant with the
   realistic sensor noise and quantization ("noise" plant); for ``drc-i`` also the eight ideal
   plants with one of J_m, J_l, B_m, B_l off by +/- 30 % ("mismatch" plants; the controller
   keeps the nominal values).
2. Test: a 1 Nm torque step at t = 0 from rest at each level, ``duration[name]`` seconds.
3. Cost of one response on a "step" plant (Eq. D1), in seconds::

       J = IAE + w_t t_s + w_o max(0, OS - OS_allow) + w_u max(0, max|u| / tau_max - u_allow)
           + w_e max(0, e_tail - e_allow) + w_s [not settled]

   with IAE the integral of |tau - r| / 1 Nm [s], t_s the 2 % settling time [s] (the record
   length when it never settles), OS the overshoot fraction, e_tail the largest error
   fraction over the last 20 % of the record. On the plant with sensor noise the cost is
   J_n = w_n RMS((tau - r) / 1 Nm) over the last 20 % (Eq. D2). A candidate's cost is the sum
   over the step and noise plants, plus for ``drc-i`` the worst Eq. (D1) over the mismatch
   plants.
4. Search: the cross-entropy method in the logarithm of every gain, with a seeded Generator.
   All candidates of one iteration run as the N rows of one batched simulation (N = levels x
   population x plants), so the whole design takes about a minute on two cores. ``pid`` has one
   gain set scored by the sum of its costs over the four levels; ``gs``, ``drc`` and ``drc-i``
   have one set per level.
5. Verification (:mod:`agents.classical.verification`): nominal, realistic, mismatch and fixed-gain
   checks; their metrics go into the file under ``"checks"`` and are printed as tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.classical.controller import Controller
from agents.classical.drc import DRC, DRCGains, UncertaintySet, design_epsilon
from agents.classical.gain_scheduling import GainScheduledPID
from agents.classical.gains import GAINS_PATH, REGENERATE, params_record
from agents.classical.pid import PID, PIDGains
from agents.classical.rollout import StepMetrics, simulate, step_metrics
from agents.classical.verification import gains_table, mismatch_plants, run_checks, tables
from dvsa_gym.params import DVSAParams, NonIdealities
from dvsa_gym.simulator import Simulator

CONTROLLERS = ("pid", "gs", "drc", "drc-i")


@dataclass(frozen=True)
class CostWeights:
    """Weights and allowances of Eq. (D1) for one controller."""

    settling: float = 0.2
    """w_t [-] per second of settling time."""
    overshoot: float = 1.0
    """w_o [s] per unit of overshoot fraction above ``overshoot_allowed``."""
    overshoot_allowed: float = 0.01
    """OS_allow [-]."""
    saturation: float = 1.0
    """w_u [s] per unit of max|u| / tau_max above ``saturation_allowed``."""
    saturation_allowed: float = 0.8
    """u_allow [-]: keep the peak command 20 % below the motor limit."""
    tail_error: float = 1.0
    """w_e [s] per unit of tail error above ``tail_error_allowed`` (max |tau - r| / 1 Nm over
    the last 20 % of the record: a response that still rings or slowly diverges)."""
    tail_error_allowed: float = 0.005
    """e_allow [-]."""
    unsettled: float = 0.1
    """Extra cost [s] of a response that ends outside the 2 % band."""
    noise: float = 0.1
    """w_n [s] per unit of RMS error over the last 20 % of the record on the plant with sensor
    noise (Eq. D2): the price of amplifying the 2e-6 rad deflection noise."""


@dataclass(frozen=True)
class DesignConfig:
    """Settings of the design run (all saved in gains.json)."""

    control_period: float = 1e-4
    """T [s] of the controllers (10 kHz, the env's default)."""
    duration: dict[str, float] = field(
        default_factory=lambda: {"pid": 0.3, "gs": 0.1, "drc": 0.1, "drc-i": 0.1}
    )
    """Length of the design step responses [s]: 0.1 s for the controllers that must settle in
    20-50 ms; 0.3 s for the one-gain-set PID, whose slow integral action needs longer (the
    paper's PID takes 0.455 s at the lowest level, Sec. 5.1)."""
    step: float = 1.0
    """Height of the design step [Nm] (paper Sec. 5.1)."""
    population: int = 32
    """Candidates per gain set and iteration."""
    elite: int = 6
    """Best candidates that define the next sampling distribution."""
    iterations: int = 16
    """Cross-entropy iterations (the first draws uniformly over the search box)."""
    smoothing: float = 0.7
    """Weight of the new elite statistics in the distribution update."""
    seed: int = 0
    """Seed of the candidate draws."""
    mismatch: float = 0.3
    """+/- fraction of the single-parameter mismatch plants used for ``drc-i``."""
    weights: dict[str, CostWeights] = field(
        default_factory=lambda: {
            "pid": CostWeights(),
            "gs": CostWeights(),
            "drc": CostWeights(overshoot_allowed=0.003),
            "drc-i": CostWeights(overshoot_allowed=0.003),
        }
    )
    """Eq. (D1) weights per controller; ``drc`` and ``drc-i`` allow less overshoot (the paper's
    claim for DRC is no overshoot)."""
    mismatch_weights: CostWeights = CostWeights(
        overshoot_allowed=0.03, tail_error_allowed=0.01, settling=0.05
    )
    """Eq. (D1) weights of the mismatch plants of ``drc-i`` (aim: OS <= 5 %, final error <=
    2 %)."""


@dataclass(frozen=True)
class SearchSpace:
    """Names and log-uniform bounds of one gain set's free parameters."""

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    initial: tuple[float, ...]
    """Centre of the first sampling distribution (a physically motivated guess)."""


PID_SPACE = SearchSpace(
    names=("kp", "ki", "kd", "prefilter_bandwidth"),
    low=(1e-3, 1.0, 1e-7, 30.0),
    high=(3.0, 1e4, 3e-3, 3000.0),
    # A start in the middle of the box in the units that matter: loop gain N kp = 1, integral
    # pole N ki = 1000 rad/s, derivative damping N omega kd / 2 = 0.1 at the 52 Hz level,
    # prefilter settling in 15 ms. The first iteration samples the whole box anyway.
    initial=(0.05, 50.0, 3e-5, 400.0),
)
DRC_SPACE = SearchSpace(
    names=("k1", "k2", "prefilter_bandwidth"),
    low=(10.0, 1e-3, 30.0),
    high=(2e4, 1.0, 3000.0),
    # k1, k2/theta_0 ~ 1000 rad/s: well inside the 10 kHz sampling; omega_f as for PID.
    initial=(500.0, 0.1, 400.0),
)
DRCI_SPACE = SearchSpace(
    names=("k1", "k2", "prefilter_bandwidth", "integral_pole"),
    low=(10.0, 1e-3, 30.0, 1.0),
    high=(2e4, 1.0, 3000.0, 3000.0),
    initial=(500.0, 0.1, 400.0, 50.0),
)


def response_cost(m: StepMetrics, w: CostWeights, duration: float, limit: float) -> np.ndarray:
    """Eq. (D1) for every row of ``m``."""
    unsettled = ~np.isfinite(m.settling_time)
    t_s = np.where(unsettled, duration, m.settling_time)
    cost = (
        m.iae
        + w.settling * t_s
        + w.overshoot * np.maximum(m.overshoot - w.overshoot_allowed, 0.0)
        + w.saturation * np.maximum(m.peak_motor_torque / limit - w.saturation_allowed, 0.0)
        + w.tail_error * np.maximum(m.tail_error - w.tail_error_allowed, 0.0)
        + w.unsettled * unsettled
    )
    return np.where(np.isfinite(cost), cost, 1e3)


def noise_cost(m: StepMetrics, w: CostWeights) -> np.ndarray:
    """Eq. (D2): w_n times the RMS tail error on the plant with sensor noise."""
    cost = w.noise * m.tail_rms
    return np.where(np.isfinite(cost), cost, 1e3)


def pid_controller(params: DVSAParams, dt: float, x: dict[str, np.ndarray]) -> Controller:
    return PID(params, dt, PIDGains(**x))


def gs_controller(params: DVSAParams, dt: float, x: dict[str, np.ndarray]) -> Controller:
    gains = PIDGains(**x)
    return GainScheduledPID(params, dt, [gains] * params.num_levels)


def drc_controller(
    params: DVSAParams, dt: float, x: dict[str, np.ndarray], integral: bool
) -> Controller:
    gains = DRCGains(**x)
    return DRC(params, dt, [gains] * params.num_levels, integral=integral)


@dataclass(frozen=True)
class Case:
    """One plant the candidates are scored on."""

    label: str
    true_params: DVSAParams
    nonidealities: NonIdealities
    role: str
    """``"step"``: Eq. (D1) added; ``"noise"``: Eq. (D2) added; ``"mismatch"``: the maximum of
    Eq. (D1) with ``mismatch_weights`` over all mismatch plants added."""


def design_cases(name: str, params: DVSAParams, config: DesignConfig) -> list[Case]:
    """The plants of step 1 of the procedure (module docstring)."""
    ideal = NonIdealities.ideal()
    delayed = dataclasses.replace(ideal, actuation_delay=True)
    real = NonIdealities.realistic()
    noisy = dataclasses.replace(
        delayed,
        deflection_noise_std=real.deflection_noise_std,
        deflection_resolution=real.deflection_resolution,
        velocity_noise_std=real.velocity_noise_std,
    )
    cases = [
        Case("nominal", params, ideal, "step"),
        Case("nominal+delay", params, delayed, "step"),
        Case("nominal+delay+sensor noise", params, noisy, "noise"),
    ]
    if name == "drc-i":
        cases += [
            Case(label, q, ideal, "mismatch")
            for label, q in mismatch_plants(params, config.mismatch)
        ]
    return cases


class Problem:
    """Batched scoring of candidate gain sets for one controller (see the module docstring)."""

    def __init__(self, name: str, params: DVSAParams, config: DesignConfig) -> None:
        self.name = name
        self.params = params
        self.config = config
        self.space = {"pid": PID_SPACE, "gs": PID_SPACE, "drc": DRC_SPACE, "drc-i": DRCI_SPACE}[
            name
        ]
        self.groups = 1 if name == "pid" else params.num_levels
        self.cases = design_cases(name, params, config)
        self.duration = config.duration[name]

    def evaluate(self, x: np.ndarray) -> np.ndarray:
        """x (groups, P, D) parameter values -> cost (groups, P)."""
        cfg, p = self.config, self.params
        L = p.num_levels
        G, P, _ = x.shape
        level = np.repeat(np.arange(L), P)  # row = level * P + candidate
        cand = np.tile(np.arange(P), L)
        group = np.zeros_like(level) if self.groups == 1 else level
        values = {n: x[group, cand, i] for i, n in enumerate(self.space.names)}
        C = len(self.cases)
        rows = {n: np.tile(v, C) for n, v in values.items()}
        row_level = np.tile(level, C)
        dt = cfg.control_period
        if self.name == "pid":
            controller = pid_controller(p, dt, rows)
        elif self.name == "gs":
            controller = gs_controller(p, dt, rows)
        else:
            controller = drc_controller(p, dt, rows, self.name == "drc-i")
        sims = [Simulator(c.true_params, c.nonidealities, dt, num_envs=L * P) for c in self.cases]
        steps = round(self.duration / dt)
        rng = np.random.default_rng(cfg.seed)  # the same noise for every iteration
        traj = simulate(controller, sims, cfg.step, steps, initial_level=row_level, rng=rng)
        m = step_metrics(traj, cfg.step)
        limit = p.motor_torque_limit
        w = cfg.weights[self.name]
        step = response_cost(m, w, self.duration, limit).reshape(C, L, P)
        noise = noise_cost(m, w).reshape(C, L, P)
        worst = response_cost(m, cfg.mismatch_weights, self.duration, limit).reshape(C, L, P)
        role = np.array([c.role for c in self.cases])
        total = step[role == "step"].sum(axis=0) + noise[role == "noise"].sum(axis=0)
        if (role == "mismatch").any():
            total = total + worst[role == "mismatch"].max(axis=0)
        if self.groups == 1:
            return total.sum(axis=0)[None]
        return total


def cross_entropy(
    evaluate: Callable[[np.ndarray], np.ndarray],
    space: SearchSpace,
    groups: int,
    config: DesignConfig,
    rng: np.random.Generator,
    population: int,
    progress: Callable[[int, np.ndarray], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Minimize ``evaluate`` over ``groups`` independent gain sets at once.

    The first iteration samples uniformly over the log-box (plus the initial guess), the
    following ones a Gaussian in log-parameter space clipped to the bounds, refitted each
    iteration to the ``elite`` best candidates (smoothed); the best candidate seen is kept.
    Returns (best parameters (groups, D), best cost (groups,)).
    """
    lo, hi = np.log(space.low), np.log(space.high)
    D = lo.size
    mean = np.broadcast_to(np.log(space.initial), (groups, D)).copy()
    std = np.broadcast_to((hi - lo) / 6.0, (groups, D)).copy()
    best_x = np.exp(mean.copy())
    best_cost = np.full(groups, np.inf)
    P, E, a = population, config.elite, config.smoothing
    for it in range(config.iterations):
        if it == 0:
            z = lo + (hi - lo) * rng.random((groups, P, D))
            z[:, 0, :] = mean
        else:
            z = mean[:, None, :] + std[:, None, :] * rng.standard_normal((groups, P, D))
            z[:, 0, :] = np.log(best_x)  # keep the incumbent
        z = np.clip(z, lo, hi)
        cost = evaluate(np.exp(z))
        order = np.argsort(cost, axis=1)
        elite = np.take_along_axis(z, order[:, :E, None], axis=1)
        mean = (1 - a) * mean + a * elite.mean(axis=1)
        std = (1 - a) * std + a * elite.std(axis=1) + 1e-3
        top = order[:, 0]
        improved = cost[np.arange(groups), top] < best_cost
        best_cost = np.where(improved, cost[np.arange(groups), top], best_cost)
        best_x = np.where(improved[:, None], np.exp(z[np.arange(groups), top]), best_x)
        if progress is not None:
            progress(it, best_cost)
    return best_x, best_cost


def design(
    name: str, params: DVSAParams, config: DesignConfig, rng: np.random.Generator, log=print
) -> dict:
    """Gains of one controller as the JSON entry of gains.json."""
    problem = Problem(name, params, config)
    t0 = time.perf_counter()

    def progress(it: int, cost: np.ndarray) -> None:
        log(f"  {name:5s} iter {it + 1:2d}/{config.iterations}  best cost {np.round(cost, 5)}")

    # The same number of simulated rows for every controller: pid's single gain set gets the
    # population of all four per-level sets.
    population = config.population * params.num_levels // problem.groups
    x, cost = cross_entropy(
        problem.evaluate, problem.space, problem.groups, config, rng, population, progress
    )
    log(f"  {name}: {time.perf_counter() - t0:.1f} s")
    sets = [dict(zip(problem.space.names, map(float, row), strict=True)) for row in x]
    if name == "pid":
        return {"gains": sets[0], "cost": float(cost[0])}
    if name == "gs":
        return {"levels": sets, "cost": cost.tolist()}
    for s in sets:
        s.setdefault("integral_pole", 0.0)
    uncertainty = UncertaintySet()
    epsilon, bound = design_epsilon(params, uncertainty, config.control_period)
    return {
        "levels": sets,
        "uncertainty": dataclasses.asdict(uncertainty),
        "epsilon": epsilon,
        "design_bound": bound,
        "cost": cost.tolist(),
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    defaults = DesignConfig()
    parser = argparse.ArgumentParser(
        prog="python -m agents.classical.design",
        description="Design PID, gain-scheduled PID, DRC and DRC-I gains (1 Nm step at every "
        "level on the nominal model: ideal, with the one-period delay, with sensor noise; "
        "drc-i also on +/-30 % mismatch plants), check them and write agents/classical/gains.json.",
    )
    parser.add_argument(
        "--output",
        type=Path,
        default=GAINS_PATH,
        help=f"gains file to write (default: {GAINS_PATH})",
    )
    parser.add_argument(
        "--controllers",
        nargs="+",
        default=list(CONTROLLERS),
        choices=CONTROLLERS,
        help="controllers to design (default: all)",
    )
    parser.add_argument(
        "--control-period",
        type=float,
        default=defaults.control_period,
        help=f"control period T [s] (default: {defaults.control_period})",
    )
    parser.add_argument(
        "--iterations",
        type=int,
        default=defaults.iterations,
        help=f"cross-entropy iterations (default: {defaults.iterations})",
    )
    parser.add_argument(
        "--population",
        type=int,
        default=defaults.population,
        help=f"candidates per gain set and iteration (default: {defaults.population})",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=defaults.seed,
        help=f"seed of the candidate draws (default: {defaults.seed})",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    config = DesignConfig(
        control_period=args.control_period,
        iterations=args.iterations,
        population=args.population,
        seed=args.seed,
    )
    params = DVSAParams()
    previous = json.loads(args.output.read_text()) if args.output.exists() else {}
    data = {
        "regenerate": REGENERATE,
        "design": {
            "params": params_record(params),
            "control_period": config.control_period,
            "config": json.loads(json.dumps(dataclasses.asdict(config))),
        },
    }
    for index, name in enumerate(CONTROLLERS):
        if name in args.controllers:
            print(f"designing {name} ...", flush=True)
            rng = np.random.default_rng([config.seed, index])  # independent of the others
            data[name] = design(name, params, config, rng)
        elif name in previous:
            data[name] = previous[name]
    args.output.write_text(json.dumps(data, indent=2) + "\n")
    print("verifying ...", flush=True)
    data["checks"] = run_checks(data, params, config.control_period, args.output)
    args.output.write_text(json.dumps(data, indent=2) + "\n")
    print(gains_table(data))
    print()
    print(tables(data))
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
