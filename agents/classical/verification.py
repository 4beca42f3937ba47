"""Verification of the designed gains: the numbers of docs/controllers.md.

``python -m agents.classical.verification`` reruns every check on the gains in
``agents/classical/gains.json`` and
prints the tables; ``python -m agents.classical.design`` runs the same checks after a design and
stores
them in the file under ``"checks"``. All checks are 1 Nm steps from rest at t = 0, one row per
stiffness level:

- ``nominal``: nominal parameters, ``NonIdealities.ideal()`` (the floors);
- ``realistic``: ``NonIdealities.realistic()`` (noise, quantization, friction, torque-speed
  saturation, one-period delay), seed 0;
- ``mismatch``: the eight plants with one of J_m, J_l, B_m, B_l off by +/- 30 % (ideal), the
  worst case per level;
- ``fixed_gains``: the gain-scheduled PID's set of level k used, fixed, at every level j (what
  "one PID gain set" means when it is tuned for one level, paper Sec. 5.1).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.classical.gains import GAINS_PATH
from agents.classical.pid import PID, PIDGains
from agents.classical.rollout import StepMetrics, simulate, step_metrics
from dvsa_gym.params import DVSAParams, NonIdealities
from dvsa_gym.simulator import Simulator

CONTROLLERS = ("pid", "gs", "drc", "drc-i")
RECORD = 0.5
"""Length of the nominal and realistic records [s] (the slow PID settles within 0.1 s)."""
SHORT_RECORD = 0.3
"""Length of the mismatch and fixed-gain records [s]."""


def _finite(values: np.ndarray) -> list[float | None]:
    """JSON-friendly list: a non-finite entry (a response that never settles) becomes None."""
    return [float(v) if np.isfinite(v) else None for v in np.asarray(values, dtype=float).ravel()]


def _metrics(m: StepMetrics, rows: slice | None = None) -> dict[str, list[float | None]]:
    rows = rows if rows is not None else slice(None)
    return {k: _finite(np.asarray(v)[rows]) for k, v in vars(m).items()}


def mismatch_plants(params: DVSAParams, fraction: float) -> list[tuple[str, DVSAParams]]:
    """The eight single-parameter mismatch cases: one of J_m, J_l, B_m, B_l times 1 -/+ f."""
    cases = []
    for name in ("motor_inertia", "load_inertia", "motor_damping", "load_damping"):
        for sign in (-1, 1):
            label = f"{name}{'+' if sign > 0 else '-'}{fraction:g}"
            value = getattr(params, name) * (1 + sign * fraction)
            cases.append((label, params.replace(**{name: value})))
    return cases


def check_controller(
    name: str, params: DVSAParams, control_period: float, path: Path | None = None
) -> dict:
    """Nominal, realistic and mismatch step metrics of one designed controller."""
    from agents.classical import make_controller

    L = params.num_levels
    dt = control_period
    levels = np.arange(L)
    out = {}
    controller = make_controller(name, params, dt, gains_path=path)
    sims = [
        Simulator(params, NonIdealities.ideal(), dt, num_envs=L),
        Simulator(params, NonIdealities.realistic(), dt, num_envs=L),
    ]
    traj = simulate(
        controller,
        sims,
        1.0,
        round(RECORD / dt),
        initial_level=np.tile(levels, 2),
        rng=np.random.default_rng(0),
    )
    m = step_metrics(traj, 1.0)
    out["nominal"] = _metrics(m, slice(0, L))
    out["realistic"] = _metrics(m, slice(L, 2 * L))
    cases = mismatch_plants(params, 0.3)
    controller = make_controller(name, params, dt, gains_path=path)
    sims = [Simulator(q, NonIdealities.ideal(), dt, num_envs=L) for _, q in cases]
    traj = simulate(
        controller, sims, 1.0, round(SHORT_RECORD / dt), initial_level=np.tile(levels, len(cases))
    )
    m = step_metrics(traj, 1.0)
    worst = {
        k: _finite(np.asarray(v).reshape(len(cases), L).max(axis=0)) for k, v in vars(m).items()
    }
    out["mismatch_worst"] = worst
    out["mismatch_cases"] = [label for label, _ in cases]
    return out


def fixed_gain_study(params: DVSAParams, control_period: float, gs_levels: list[dict]) -> dict:
    """Overshoot and settling time of the gain-scheduled set of level k, fixed, at level j."""
    L = params.num_levels
    dt = control_period
    rows = [PIDGains(**g) for g in gs_levels]
    stacked = PIDGains(
        **{
            field: np.repeat([getattr(g, field) for g in rows], L)
            for field in ("kp", "ki", "kd", "prefilter_bandwidth", "derivative_filter")
        }
    )
    controller = PID(params, dt, stacked)
    sim = Simulator(params, NonIdealities.ideal(), dt, num_envs=L * L)
    traj = simulate(
        controller, sim, 1.0, round(SHORT_RECORD / dt), initial_level=np.tile(np.arange(L), L)
    )
    m = step_metrics(traj, 1.0)
    return {
        name: [_finite(row) for row in np.asarray(getattr(m, name)).reshape(L, L)]
        for name in ("overshoot", "settling_time", "peak_motor_torque")
    }


def run_checks(data: dict, params: DVSAParams, control_period: float, path: Path) -> dict:
    """All checks of the module docstring for the gains in ``data`` (stored at ``path``)."""
    checks = {name: check_controller(name, params, control_period, path) for name in CONTROLLERS}
    checks["fixed_gains"] = fixed_gain_study(params, control_period, data["gs"]["levels"])
    return checks


def _ms(t: float | None) -> str:
    return "never" if t is None or not np.isfinite(t) else f"{1e3 * t:.1f}"


def tables(data: dict) -> str:
    """The checks stored in ``data["checks"]`` as text tables (docs/controllers.md)."""
    checks = data["checks"]
    out = [f"Nominal ideal model, 1 Nm step, {RECORD} s record"]
    out.append("controller level  settle[ms]  overshoot[%]  max|u|[Nm]  final err[%]")
    for name in CONTROLLERS:
        m = checks[name]["nominal"]
        for j in range(len(m["overshoot"])):
            out.append(
                f"{name:10s} {j:5d}  {_ms(m['settling_time'][j]):>10s}  "
                f"{100 * m['overshoot'][j]:12.2f}  {m['peak_motor_torque'][j]:10.3f}  "
                f"{100 * m['final_error'][j]:12.3f}"
            )
    out.append("")
    out.append(f"NonIdealities.realistic(), 1 Nm step, {RECORD} s record, seed 0")
    out.append("controller level  overshoot[%]  tail RMS err[%]  tail max err[%]  max|u|[Nm]")
    for name in CONTROLLERS:
        m = checks[name]["realistic"]
        for j in range(len(m["overshoot"])):
            out.append(
                f"{name:10s} {j:5d}  {100 * m['overshoot'][j]:12.2f}  "
                f"{100 * m['tail_rms'][j]:15.2f}  {100 * m['tail_error'][j]:15.2f}  "
                f"{m['peak_motor_torque'][j]:10.3f}"
            )
    out.append("")
    out.append(f"Worst of the 8 single-parameter +/-30 % mismatch plants (ideal), {SHORT_RECORD} s")
    out.append("controller level  settle[ms]  overshoot[%]  final err[%]")
    for name in CONTROLLERS:
        m = checks[name]["mismatch_worst"]
        for j in range(len(m["overshoot"])):
            out.append(
                f"{name:10s} {j:5d}  {_ms(m['settling_time'][j]):>10s}  "
                f"{100 * m['overshoot'][j]:12.2f}  {100 * m['final_error'][j]:12.3f}"
            )
    out.append("")
    out.append(
        "Gain-scheduled PID set of level k used fixed at level j: overshoot [%] / settle [ms]"
    )
    f = checks["fixed_gains"]
    L = len(f["overshoot"])
    out.append("gains of  " + "".join(f"     at level {j}" for j in range(L)))
    for k in range(L):
        cells = "".join(
            f"  {100 * f['overshoot'][k][j]:7.1f} / {_ms(f['settling_time'][k][j]):>5s}"
            for j in range(L)
        )
        out.append(f"level {k}  {cells}")
    return "\n".join(out)


def gains_table(data: dict) -> str:
    """The designed gains as text."""
    out = []
    g = data["pid"]["gains"]
    out.append(
        f"pid (all levels): kp={g['kp']:.4g} ki={g['ki']:.4g} 1/s kd={g['kd']:.4g} s "
        f"omega_f={g['prefilter_bandwidth']:.4g} rad/s"
    )
    for j, g in enumerate(data["gs"]["levels"]):
        out.append(
            f"gs level {j}: kp={g['kp']:.4g} ki={g['ki']:.4g} 1/s kd={g['kd']:.4g} s "
            f"omega_f={g['prefilter_bandwidth']:.4g} rad/s"
        )
    for name in ("drc", "drc-i"):
        for j, g in enumerate(data[name]["levels"]):
            out.append(
                f"{name} level {j}: k1={g['k1']:.4g} rad/s k2={g['k2']:.4g} Nm s/rad "
                f"omega_f={g['prefilter_bandwidth']:.4g} rad/s p_I={g['integral_pole']:.4g} rad/s"
            )
        out.append(
            f"{name}: epsilon={data[name]['epsilon']:.4g} Nm rad/s, "
            f"h*={data[name]['design_bound']:.4g} Nm"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m agents.classical.verification",
        description="Rerun the verification checks on the designed gains and print the tables.",
    )
    parser.add_argument(
        "--gains", type=Path, default=GAINS_PATH, help=f"gains file (default: {GAINS_PATH})"
    )
    parser.add_argument(
        "--write", action="store_true", help="store the checks in the gains file as well"
    )
    args = parser.parse_args(argv)
    data = json.loads(args.gains.read_text())
    params = DVSAParams()
    period = data["design"]["control_period"]
    data["checks"] = run_checks(data, params, period, args.gains)
    if args.write:
        args.gains.write_text(json.dumps(data, indent=2) + "\n")
    print(gains_table(data))
    print()
    print(tables(data))


if __name__ == "__main__":
    main()
