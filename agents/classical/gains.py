"""The designed controller gains: ``agents/classical/gains.json``, written by ``python -m
agents.classical.design``.

The file records, beside each controller's gains, the parameters and control period they were
designed for, the design settings and the step-response metrics they achieved. Controllers load
it through their ``from_gains`` class methods; a mismatch between the design's parameters or
period and the ones asked for gives a warning (the gains are continuous-time quantities and stay
usable, but they were not designed for that plant).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from functools import lru_cache
from pathlib import Path

from dvsa_gym.params import DVSAParams

GAINS_PATH = Path(__file__).with_name("gains.json")
"""Default location of the designed gains."""
REGENERATE = "python -m agents.classical.design"
"""The command that regenerates :data:`GAINS_PATH`."""


@lru_cache(maxsize=8)
def _read(path: str, modified_ns: int) -> dict:
    with open(path) as f:
        return json.load(f)


def params_record(params: DVSAParams) -> dict:
    """JSON-friendly dict of a parameter set (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(params)))


def load_gains(
    path: str | Path | None = None,
    params: DVSAParams | None = None,
    control_period: float | None = None,
) -> dict:
    """The gains file as a dict; warns when it was designed for other params or period.

    A parameter the file does not record (a field added after the design, such as
    ``joint_torque_limit``, which only ends episodes) is taken as unchanged."""
    path = Path(path) if path is not None else GAINS_PATH
    if not path.exists():
        raise FileNotFoundError(f"no designed gains at {path}; run `{REGENERATE}` to create them")
    data = _read(str(path.resolve()), path.stat().st_mtime_ns)
    design = data.get("design", {})
    recorded = design.get("params")
    current = params_record(params) if params is not None else None
    if current is not None and (
        recorded is None or any(recorded.get(k, v) != v for k, v in current.items())
    ):
        warnings.warn(
            f"gains in {path} were designed for other parameters; run `{REGENERATE}` for these",
            stacklevel=3,
        )
    period = design.get("control_period")
    if control_period is not None and not (
        period is not None and math.isclose(period, control_period, rel_tol=1e-9)
    ):
        warnings.warn(
            f"gains in {path} were designed for control_period={period} s, used at "
            f"{control_period} s; run `{REGENERATE}` with --control-period",
            stacklevel=3,
        )
    return data
