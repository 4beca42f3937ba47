"""Field checks of the scenario schema: each raises :class:`ScenarioError` naming the field, the
value and what is allowed."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence

import numpy as np


# ---------------------------------------------------------------------------------------- errors
class ScenarioError(ValueError):
    """An invalid scenario field.

    ``field`` is the path of the offending field inside the scenario (``"reference[2].duration"``)
    or, for an object built directly in Python, the field of that object (``"duration"``);
    ``problem`` says what is wrong and what is allowed.
    """

    def __init__(self, field: str, problem: str, owner: str | None = None) -> None:
        self.field = field
        self.problem = problem
        prefix = f"{owner}." if owner else ""
        super().__init__(f"{prefix}{field} {problem}")

    def within(self, prefix: str) -> ScenarioError:
        """The same error, with its field path placed under ``prefix`` (e.g. ``reference[2]``)."""
        return ScenarioError(f"{prefix}.{self.field}", self.problem)


MAX_DURATION = 3600.0
"""Bound of every scenario time and duration [s]: one hour. How many steps an episode may take
is bounded separately, by ``TaskConfig.max_steps_per_episode`` (memory grows with it)."""
MAX_TORQUE = 1e4
"""Bound of |reference|, |offset|, |amplitude| and |disturbance| [Nm]: above the 7452 Nm that
the stiffest ``paper`` level holds at the deflection limit (K_3 x 11.46 deg), so every physical
torque fits, and far inside float32 (3.4e38), so no observation overflows."""
MAX_FREQUENCY = 1e4
"""Bound of every frequency [Hz]: the 10 kHz control rate (a sine above its Nyquist rate of
5 kHz aliases; 10 kHz is left as the loosest round bound)."""
MAX_PHASE = 1e3
"""Bound of |phase| [rad]."""
FIELD_BOUNDS: dict[str, tuple[float, str]] = {
    "t": (MAX_DURATION, "s"),
    "duration": (MAX_DURATION, "s"),
    "value": (MAX_TORQUE, "Nm"),
    "start": (MAX_TORQUE, "Nm"),
    "to": (MAX_TORQUE, "Nm"),
    "offset": (MAX_TORQUE, "Nm"),
    "amplitude": (MAX_TORQUE, "Nm"),
    "phase": (MAX_PHASE, "rad"),
    "frequency": (MAX_FREQUENCY, "Hz"),
    "f0": (MAX_FREQUENCY, "Hz"),
    "f1": (MAX_FREQUENCY, "Hz"),
}
"""|value| bound and unit of each numeric scenario field (docs/scenarios.md, "Bounds")."""


def _number(field: str, value: object) -> float:
    """``value`` as a finite float within its field's bound (:data:`FIELD_BOUNDS`); bools and
    non-numbers are refused."""
    bound = FIELD_BOUNDS.get(field)
    if type(value) is float and math.isfinite(value):  # the common case, checked first
        if bound is None or abs(value) <= bound[0]:
            return value
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ScenarioError(field, f"must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(field, f"must be finite, got {value!r}")
    if bound is not None and abs(value) > bound[0]:
        limit, unit = bound
        symmetric = f"in [-{limit:g}, {limit:g}] {unit}"
        allowed = f"<= {limit:g} {unit}" if unit in ("s", "Hz") else symmetric
        raise ScenarioError(field, f"must be {allowed}, got {value!r}")
    return value


def _positive(field: str, value: object, *, allow_inf: bool = False) -> float:
    """``value`` as a float > 0 (``inf`` allowed only with ``allow_inf``)."""
    if allow_inf and isinstance(value, float) and value == math.inf:
        return value
    value = _number(field, value)
    if value <= 0:
        raise ScenarioError(field, f"must be > 0, got {value!r}")
    return value


def _non_negative(field: str, value: object) -> float:
    value = _number(field, value)
    if value < 0:
        raise ScenarioError(field, f"must be >= 0, got {value!r}")
    return value


def _integer(field: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ScenarioError(field, f"must be an integer, got {value!r}")
    return int(value)


def _boolean(field: str, value: object) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ScenarioError(field, f"must be true or false, got {value!r}")
    return bool(value)


def _choice(field: str, value: object, choices: Sequence[str]) -> str:
    if value not in choices:
        raise ScenarioError(field, f"must be one of {sorted(choices)}, got {value!r}")
    return str(value)


def _set(obj: object, name: str, value: object) -> None:
    """Normalize a frozen dataclass field in ``__post_init__`` (int -> float, list -> tuple)."""
    object.__setattr__(obj, name, value)


@functools.cache
def _fields(cls: type) -> tuple[dataclasses.Field, ...]:
    """``dataclasses.fields`` of a dataclass, looked up once per class."""
    return dataclasses.fields(cls)


def _check_unused(obj: object, kind: str, used: Sequence[str], fields: Sequence[str]) -> None:
    """Refuse fields that ``kind`` does not use but that were given a non-default value."""
    for f in _fields(type(obj)):
        if f.name in fields and f.name not in used and getattr(obj, f.name) != f.default:
            raise ScenarioError(
                f.name,
                f"is not used by kind {kind!r} (set only {sorted(used)}), "
                f"got {getattr(obj, f.name)!r}",
            )


# ------------------------------------------------------------------------------ JSON helpers
def _require_mapping(field: str, d: object) -> None:
    if not isinstance(d, Mapping):
        where = field or "the entry"
        raise ScenarioError(where, f"must be a JSON object, got {type(d).__name__} {d!r}")


def _get(d: Mapping, name: str) -> object:
    if name not in d:
        raise ScenarioError(name, "is required")
    return d[name]


def _refuse_unknown(d: Mapping, allowed: Sequence[str], context: str = "") -> None:
    for key in d:
        if key not in allowed:
            where = f" {context}" if context else ""
            raise ScenarioError(str(key), f"is not a known field{where}; allowed: {list(allowed)}")


def _list_of(d: Mapping, name: str, parse, default: tuple = ()) -> tuple:
    """Parse ``d[name]`` (a JSON list) with ``parse``; errors get the path ``name[i].field``."""
    if name not in d:
        return default
    items = d[name]
    if not isinstance(items, list | tuple):
        raise ScenarioError(name, f"must be a list, got {type(items).__name__} {items!r}")
    parsed = []
    for i, item in enumerate(items):
        if not isinstance(item, Mapping):
            raise ScenarioError(
                f"{name}[{i}]", f"must be a JSON object, got {type(item).__name__} {item!r}"
            )
        try:
            parsed.append(parse(item))
        except ScenarioError as error:
            raise error.within(f"{name}[{i}]") from None
    return tuple(parsed)
