"""Scenarios as data: what the joint is asked to do, and what the world does to it.

A :class:`Scenario` is a torque-reference timeline, a stiffness-request schedule, a contact
schedule and a list of disturbances, in SI units: seconds from the episode start, Nm at the joint
for the reference, Nm on the named side for disturbances. Scenarios are frozen dataclasses, read
from and written to JSON, and evaluated for N environments at once by :class:`ScenarioBatch`.
No Gymnasium here: NumPy only.

``docs/scenarios.md`` is the home of the equations implemented here: the reference segments
step, ramp, sine and chirp (Eqs. S1-S4), the piece form that evaluation compiles them to
(Eq. S5), and the disturbances (Eqs. S6-S7); it also documents the JSON format, the registered
scenarios and the random generator's distribution.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import tempfile
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "ContactEvent",
    "Disturbance",
    "RANDOM_SCENARIO",
    "ReferenceSegment",
    "SCENARIOS",
    "SCENARIO_NAMES",
    "Scenario",
    "ScenarioBatch",
    "ScenarioError",
    "StiffnessRequest",
    "load_scenario",
    "random_scenario",
    "save_scenario",
    "scenario_names",
]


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


def _number(field: str, value: object) -> float:
    """``value`` as a finite float; bools and non-numbers are refused."""
    if type(value) is float and math.isfinite(value):  # the common case, checked first
        return value
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ScenarioError(field, f"must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(field, f"must be finite, got {value!r}")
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


# ----------------------------------------------------------------------------------- components
_REFERENCE_FIELDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "step": (("value",), ()),
    "ramp": (("to", "duration"), ("start",)),
    "sine": (("amplitude", "frequency"), ("offset", "phase")),
    "chirp": (("amplitude", "f0", "f1", "duration"), ("offset",)),
}
"""Per reference kind: (fields required in JSON, optional fields). ``kind`` and ``t`` always."""
_REFERENCE_PARAMETERS = (
    "value",
    "start",
    "to",
    "duration",
    "offset",
    "amplitude",
    "frequency",
    "phase",
    "f0",
    "f1",
)


@dataclass(frozen=True)
class ReferenceSegment:
    """One segment of the joint-torque reference, Eqs. (S1)-(S4). Starts at ``t``, lasts until the
    next segment starts (the last one until the end of the scenario).

    Build one with the kind's constructor (:meth:`step`, :meth:`ramp`, :meth:`sine`,
    :meth:`chirp`); setting a field that the kind does not use raises :class:`ScenarioError`.
    """

    kind: str
    """One of ``"step"``, ``"ramp"``, ``"sine"``, ``"chirp"``."""
    t: float
    """t_0 [s], start time of the segment, >= 0."""
    value: float = 0.0
    """step: the constant reference [Nm]."""
    start: float | None = None
    """ramp: value at t_0 [Nm]; None = continue from the previous segment's value at t_0 (0 for a
    first segment), so that the reference does not jump."""
    to: float = 0.0
    """ramp: value reached at t_0 + duration and held afterwards [Nm]."""
    duration: float | None = None
    """D [s], > 0: ramp time (ramp) or sweep time (chirp). Required for those kinds."""
    offset: float = 0.0
    """sine, chirp: centre value [Nm]; a chirp holds it after its sweep."""
    amplitude: float = 0.0
    """A [Nm], sine, chirp."""
    frequency: float = 0.0
    """f [Hz], > 0, sine."""
    phase: float = 0.0
    """phi [rad], sine, phase at t_0."""
    f0: float = 0.0
    """f_0 [Hz], >= 0, chirp: instantaneous frequency at t_0."""
    f1: float = 0.0
    """f_1 [Hz], >= 0, chirp: instantaneous frequency at t_0 + duration."""

    def __post_init__(self) -> None:
        try:
            self._validate()
        except ScenarioError as error:
            raise ScenarioError(error.field, error.problem, owner="ReferenceSegment") from None

    def _validate(self) -> None:
        kind = _choice("kind", self.kind, tuple(_REFERENCE_FIELDS))
        _set(self, "t", _non_negative("t", self.t))
        required, optional = _REFERENCE_FIELDS[kind]
        _check_unused(self, kind, required + optional, _REFERENCE_PARAMETERS)
        for name in ("value", "to", "offset", "amplitude", "phase"):
            _set(self, name, _number(name, getattr(self, name)))
        if self.start is not None:
            _set(self, "start", _number("start", self.start))
        if kind in ("ramp", "chirp"):
            if self.duration is None:
                raise ScenarioError("duration", f"is required for kind {kind!r}")
            _set(self, "duration", _positive("duration", self.duration))
        if kind == "sine":
            _set(self, "frequency", _positive("frequency", self.frequency))
        for name in ("f0", "f1"):
            _set(self, name, _non_negative(name, getattr(self, name)))

    @classmethod
    def step(cls, t: float, value: float) -> ReferenceSegment:
        """Constant ``value`` [Nm] from ``t`` [s], Eq. (S1)."""
        return cls("step", t, value=value)

    @classmethod
    def ramp(
        cls, t: float, to: float, duration: float, start: float | None = None
    ) -> ReferenceSegment:
        """Linear from ``start`` (default: where the reference is) to ``to`` [Nm] over
        ``duration`` [s], then hold ``to``, Eq. (S2)."""
        return cls("ramp", t, start=start, to=to, duration=duration)

    @classmethod
    def sine(
        cls,
        t: float,
        amplitude: float,
        frequency: float,
        offset: float = 0.0,
        phase: float = 0.0,
    ) -> ReferenceSegment:
        """``offset + amplitude sin(2 pi frequency tau + phase)`` [Nm], Eq. (S3)."""
        return cls("sine", t, offset=offset, amplitude=amplitude, frequency=frequency, phase=phase)

    @classmethod
    def chirp(
        cls,
        t: float,
        amplitude: float,
        f0: float,
        f1: float,
        duration: float,
        offset: float = 0.0,
    ) -> ReferenceSegment:
        """Linear sweep from ``f0`` to ``f1`` [Hz] over ``duration`` [s], then hold ``offset``,
        Eq. (S4)."""
        return cls("chirp", t, offset=offset, amplitude=amplitude, f0=f0, f1=f1, duration=duration)

    def to_dict(self) -> dict:
        """The JSON object of this segment: ``kind``, ``t`` and the fields its kind uses."""
        required, optional = _REFERENCE_FIELDS[self.kind]
        out: dict = {"kind": self.kind, "t": self.t}
        for name in required + optional:
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out

    @classmethod
    def from_dict(cls, d: Mapping) -> ReferenceSegment:
        """Parse one JSON object; errors name the field (``duration must be > 0, got -1``)."""
        _require_mapping("", d)
        kind = _choice("kind", _get(d, "kind"), tuple(_REFERENCE_FIELDS))
        required, optional = _REFERENCE_FIELDS[kind]
        _refuse_unknown(d, ("kind", "t", *required, *optional), f"for kind {kind!r}")
        kwargs = {name: _get(d, name) for name in ("t", *required)}
        kwargs.update({name: d[name] for name in optional if name in d})
        try:
            return cls(kind=kind, **kwargs)
        except ScenarioError as error:
            raise ScenarioError(error.field, error.problem) from None


@dataclass(frozen=True)
class StiffnessRequest:
    """From ``t`` on, the scenario asks for stiffness ``level`` (0 = softest). Whether and when
    the joint gets there is the controller's and the switch mechanism's business."""

    t: float
    """Time of the request [s], >= 0."""
    level: int
    """Requested stiffness level, 0 <= level < num_levels (checked by
    :meth:`Scenario.validate_levels`)."""

    def __post_init__(self) -> None:
        try:
            _set(self, "t", _non_negative("t", self.t))
            level = _integer("level", self.level)
            if level < 0:
                raise ScenarioError("level", f"must be >= 0, got {level}")
            _set(self, "level", level)
        except ScenarioError as error:
            raise ScenarioError(error.field, error.problem, owner="StiffnessRequest") from None

    def to_dict(self) -> dict:
        """The JSON object ``{"t": ..., "level": ...}``."""
        return {"t": self.t, "level": self.level}

    @classmethod
    def from_dict(cls, d: Mapping) -> StiffnessRequest:
        """Parse one JSON object."""
        _require_mapping("", d)
        _refuse_unknown(d, ("t", "level"))
        try:
            return cls(t=_get(d, "t"), level=_get(d, "level"))
        except ScenarioError as error:
            raise ScenarioError(error.field, error.problem) from None


@dataclass(frozen=True)
class ContactEvent:
    """From ``t`` on, the load is in contact with the environment (``on``) or free."""

    t: float
    """Time of the event [s], >= 0."""
    on: bool
    """True: contact with the stiff environment (K_e, B_e of DVSAParams) starts; False: ends."""

    def __post_init__(self) -> None:
        try:
            _set(self, "t", _non_negative("t", self.t))
            _set(self, "on", _boolean("on", self.on))
        except ScenarioError as error:
            raise ScenarioError(error.field, error.problem, owner="ContactEvent") from None

    def to_dict(self) -> dict:
        """The JSON object ``{"t": ..., "on": ...}``."""
        return {"t": self.t, "on": self.on}

    @classmethod
    def from_dict(cls, d: Mapping) -> ContactEvent:
        """Parse one JSON object."""
        _require_mapping("", d)
        _refuse_unknown(d, ("t", "on"))
        try:
            return cls(t=_get(d, "t"), on=_get(d, "on"))
        except ScenarioError as error:
            raise ScenarioError(error.field, error.problem) from None


_DISTURBANCE_FIELDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "step": (("value",), ("duration",)),
    "sine": (("amplitude", "frequency"), ("phase", "duration")),
}
"""Per disturbance kind: (fields required in JSON, optional). ``side``, ``kind``, ``t`` always."""
_DISTURBANCE_SIDES = ("motor", "load")


@dataclass(frozen=True)
class Disturbance:
    """An external torque, Eqs. (S6)-(S7), active on [t, t + duration).

    ``side="motor"``: d_m [Nm], added to the motor torque before the gearbox (the joint feels
    about N = 20 times it). ``side="load"``: d_l [Nm], acting on the load. Several disturbances on
    one side add up.
    """

    side: str
    """``"motor"`` (d_m) or ``"load"`` (d_l)."""
    kind: str
    """``"step"`` or ``"sine"``."""
    t: float
    """t_0 [s], onset, >= 0."""
    value: float = 0.0
    """step: the constant torque [Nm]."""
    amplitude: float = 0.0
    """A [Nm], sine."""
    frequency: float = 0.0
    """f [Hz], > 0, sine."""
    phase: float = 0.0
    """phi [rad], sine, phase at t_0."""
    duration: float = math.inf
    """How long it acts [s], > 0; inf (the default, omitted in JSON) = until the end."""

    def __post_init__(self) -> None:
        try:
            self._validate()
        except ScenarioError as error:
            raise ScenarioError(error.field, error.problem, owner="Disturbance") from None

    def _validate(self) -> None:
        _choice("side", self.side, _DISTURBANCE_SIDES)
        kind = _choice("kind", self.kind, tuple(_DISTURBANCE_FIELDS))
        _set(self, "t", _non_negative("t", self.t))
        required, optional = _DISTURBANCE_FIELDS[kind]
        _check_unused(self, kind, required + optional, ("value", "amplitude", "frequency", "phase"))
        for name in ("value", "amplitude", "phase"):
            _set(self, name, _number(name, getattr(self, name)))
        if kind == "sine":
            _set(self, "frequency", _positive("frequency", self.frequency))
        _set(self, "duration", _positive("duration", self.duration, allow_inf=True))

    @classmethod
    def step(cls, side: str, t: float, value: float, duration: float = math.inf) -> Disturbance:
        """Constant ``value`` [Nm] on ``side`` during [t, t + duration), Eq. (S6)."""
        return cls(side, "step", t, value=value, duration=duration)

    @classmethod
    def sine(
        cls,
        side: str,
        t: float,
        amplitude: float,
        frequency: float,
        phase: float = 0.0,
        duration: float = math.inf,
    ) -> Disturbance:
        """``amplitude sin(2 pi frequency tau + phase)`` [Nm] on ``side``, Eq. (S7)."""
        return cls(
            side,
            "sine",
            t,
            amplitude=amplitude,
            frequency=frequency,
            phase=phase,
            duration=duration,
        )

    def to_dict(self) -> dict:
        """The JSON object; ``duration`` is left out when infinite."""
        required, optional = _DISTURBANCE_FIELDS[self.kind]
        out: dict = {"side": self.side, "kind": self.kind, "t": self.t}
        for name in required + optional:
            if not (name == "duration" and self.duration == math.inf):
                out[name] = getattr(self, name)
        return out

    @classmethod
    def from_dict(cls, d: Mapping) -> Disturbance:
        """Parse one JSON object."""
        _require_mapping("", d)
        side = _choice("side", _get(d, "side"), _DISTURBANCE_SIDES)
        kind = _choice("kind", _get(d, "kind"), tuple(_DISTURBANCE_FIELDS))
        required, optional = _DISTURBANCE_FIELDS[kind]
        _refuse_unknown(d, ("side", "kind", "t", *required, *optional), f"for kind {kind!r}")
        kwargs = {name: _get(d, name) for name in ("t", *required)}
        kwargs.update({name: d[name] for name in optional if name in d})
        try:
            return cls(side=side, kind=kind, **kwargs)
        except ScenarioError as error:
            raise ScenarioError(error.field, error.problem) from None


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


# ------------------------------------------------------------------------------------ scenario
_SCENARIO_KEYS = (
    "name",
    "description",
    "duration",
    "initial_level",
    "initial_contact",
    "reference",
    "stiffness",
    "contact",
    "disturbances",
)


@dataclass(frozen=True)
class Scenario:
    """What one episode asks of the joint and does to it. All times in seconds from the episode
    start; every event time lies in [0, duration].

    Reference segments, stiffness requests and contact events are in strictly increasing time
    order; disturbances may overlap and add up.
    """

    name: str
    """Short identifier (the registered name, or the file's choice)."""
    duration: float
    """Episode length [s], > 0 (the env truncates the episode there)."""
    reference: tuple[ReferenceSegment, ...]
    """Joint-torque reference timeline [Nm], Eqs. (S1)-(S4); 0 before the first segment."""
    stiffness: tuple[StiffnessRequest, ...] = ()
    """Stiffness-request schedule; before the first request the request is ``initial_level``."""
    initial_level: int = 0
    """Stiffness level at reset and the request until the first :class:`StiffnessRequest`."""
    contact: tuple[ContactEvent, ...] = ()
    """Contact schedule; before the first event the contact state is ``initial_contact``."""
    initial_contact: bool = False
    """Contact with the environment at reset."""
    disturbances: tuple[Disturbance, ...] = ()
    """External torques on the motor side (d_m) and the load side (d_l)."""
    description: str = ""
    """Free text for people (where the scenario comes from, what it tests)."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ScenarioError("name", f"must be a non-empty string, got {self.name!r}")
        if not isinstance(self.description, str):
            raise ScenarioError("description", f"must be a string, got {self.description!r}")
        duration = _positive("duration", self.duration)
        _set(self, "duration", duration)
        level = _integer("initial_level", self.initial_level)
        if level < 0:
            raise ScenarioError("initial_level", f"must be >= 0, got {level}")
        _set(self, "initial_level", level)
        _set(self, "initial_contact", _boolean("initial_contact", self.initial_contact))
        for name, cls in (
            ("reference", ReferenceSegment),
            ("stiffness", StiffnessRequest),
            ("contact", ContactEvent),
            ("disturbances", Disturbance),
        ):
            items = getattr(self, name)
            if not isinstance(items, list | tuple):
                raise ScenarioError(name, f"must be a tuple of {cls.__name__}, got {items!r}")
            for i, item in enumerate(items):
                if not isinstance(item, cls):
                    raise ScenarioError(f"{name}[{i}]", f"must be a {cls.__name__}, got {item!r}")
                if item.t > duration:
                    raise ScenarioError(
                        f"{name}[{i}].t", f"must be <= duration = {duration}, got {item.t}"
                    )
            if name != "disturbances":
                for i in range(1, len(items)):
                    if items[i].t <= items[i - 1].t:
                        raise ScenarioError(
                            f"{name}[{i}].t",
                            f"must be > {name}[{i - 1}].t = {items[i - 1].t} (strictly increasing "
                            f"times), got {items[i].t}",
                        )
            _set(self, name, tuple(items))

    def validate_levels(self, num_levels: int) -> None:
        """Raise :class:`ScenarioError` (a ValueError) unless every level is in [0, num_levels)."""
        levels = [("initial_level", self.initial_level)]
        levels += [(f"stiffness[{i}].level", r.level) for i, r in enumerate(self.stiffness)]
        for field, level in levels:
            if not 0 <= level < num_levels:
                raise ScenarioError(
                    field,
                    f"must be in [0, {num_levels - 1}] for {num_levels} stiffness levels, got "
                    f"{level} (scenario {self.name!r})",
                )

    def replace(self, **changes: object) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The JSON object of the scenario (docs/scenarios.md); plain Python types only."""
        return {
            "name": self.name,
            "description": self.description,
            "duration": self.duration,
            "initial_level": self.initial_level,
            "initial_contact": self.initial_contact,
            "reference": [segment.to_dict() for segment in self.reference],
            "stiffness": [request.to_dict() for request in self.stiffness],
            "contact": [event.to_dict() for event in self.contact],
            "disturbances": [disturbance.to_dict() for disturbance in self.disturbances],
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Scenario:
        """Parse and validate a JSON object. Errors are :class:`ScenarioError` (a ValueError)
        naming the field path, e.g. ``reference[2].duration must be > 0, got -1.0``."""
        _require_mapping("scenario", d)
        _refuse_unknown(d, _SCENARIO_KEYS)
        _get(d, "reference")
        return cls(
            name=_get(d, "name"),
            description=d.get("description", ""),
            duration=_get(d, "duration"),
            initial_level=d.get("initial_level", 0),
            initial_contact=d.get("initial_contact", False),
            reference=_list_of(d, "reference", ReferenceSegment.from_dict),
            stiffness=_list_of(d, "stiffness", StiffnessRequest.from_dict),
            contact=_list_of(d, "contact", ContactEvent.from_dict),
            disturbances=_list_of(d, "disturbances", Disturbance.from_dict),
        )


# ----------------------------------------------------------------------- vectorized evaluation
_TWO_PI = 2.0 * math.pi
_NUM_COEFFICIENTS = 6
"""(a_0, a_1, A, b_0, b_1, b_2) of Eq. (S5)."""


def _pieces(scenario: Scenario) -> list[tuple[float, ...]]:
    """Compile the reference of one scenario to pieces of Eq. (S5), in time order.

    Each piece is (t_start, a_0, a_1, A, b_0, b_1, b_2) and holds from t_start until the next
    piece starts. A ramp or chirp that ends before the next segment starts gets a second,
    constant piece from t_0 + D on (``to``, resp. ``offset``), so no piece needs a clip or a gate.
    The coefficients of Eq. (S5), in absolute time, follow from Eqs. (S2)-(S4) with tau = t - t_0:

    - ramp:  a_1 = (to - start) / D, a_0 = start - a_1 t_0;
    - sine:  a_0 = offset, b_1 = 2 pi f, b_0 = phi - b_1 t_0;
    - chirp: a_0 = offset, b_2 = pi (f_1 - f_0) / D, b_1 = 2 pi f_0 - 2 b_2 t_0,
      b_0 = b_2 t_0^2 - 2 pi f_0 t_0.
    """
    pieces: list[tuple[float, ...]] = []
    current = (0.0,) * _NUM_COEFFICIENTS  # the zero reference before the first segment
    segments = scenario.reference
    for j, segment in enumerate(segments):
        t0 = segment.t
        t_next = segments[j + 1].t if j + 1 < len(segments) else math.inf
        tail = None
        if segment.kind == "step":
            piece = (segment.value, 0.0, 0.0, 0.0, 0.0, 0.0)
        elif segment.kind == "ramp":
            start = _eq_s5(t0, *current) if segment.start is None else segment.start
            slope = (segment.to - start) / segment.duration
            piece = (start - slope * t0, slope, 0.0, 0.0, 0.0, 0.0)
            tail = (segment.to, 0.0, 0.0, 0.0, 0.0, 0.0)
        elif segment.kind == "sine":
            omega = _TWO_PI * segment.frequency
            piece = (segment.offset, 0.0, segment.amplitude, segment.phase - omega * t0, omega, 0.0)
        else:
            b2 = math.pi * (segment.f1 - segment.f0) / segment.duration
            omega = _TWO_PI * segment.f0
            b1 = omega - 2.0 * b2 * t0
            piece = (segment.offset, 0.0, segment.amplitude, b2 * t0 * t0 - omega * t0, b1, b2)
            tail = (segment.offset, 0.0, 0.0, 0.0, 0.0, 0.0)
        pieces.append((t0, *piece))
        current = piece
        if tail is not None and t0 + segment.duration < t_next:
            pieces.append((t0 + segment.duration, *tail))
            current = tail
    return pieces


def _eq_s5(t: float, a0: float, a1: float, A: float, b0: float, b1: float, b2: float) -> float:
    """Eq. (S5) of one piece at one time t [s]."""
    return a0 + a1 * t + A * math.sin(b0 + t * (b1 + b2 * t))


class ScenarioBatch:
    """N scenarios, one per environment, compiled to padded NumPy arrays and evaluated together.

    The reference of every row is compiled to pieces of Eq. (S5) (see :func:`_pieces`). A query
    at times t (N, k) first finds, per row, the piece at its earliest time and how many piece
    starts its times straddle. Rows that straddle none (most of them, for a short chunk of time)
    take their six coefficients as one per-row constant; the others count piece starts <= t
    element-wise (one comparison per straddled start) and gather the coefficients. The slope and
    wave terms are computed only for the rows that have them, so a batch of steps costs a copy.
    The per-step schedules (stiffness requests, contact events, disturbances) loop over their few
    columns with (N,) operations and return at once when no row has any.
    Rows are replaced with :meth:`set` (partial reset of a vector env).

    Args:
        scenarios: one scenario per row, N >= 1.
    """

    def __init__(self, scenarios: Sequence[Scenario]) -> None:
        scenarios = list(scenarios)
        if not scenarios:
            raise ValueError("ScenarioBatch needs at least one scenario, got 0")
        n = len(scenarios)
        self.num_envs = n
        """N, the number of rows."""
        self.duration = np.zeros(n)
        """Episode length of each row [s], (N,)."""
        self.initial_level = np.zeros(n, dtype=np.int64)
        """Stiffness level at reset of each row, (N,)."""
        self.initial_contact = np.zeros(n, dtype=bool)
        """Contact state at reset of each row, (N,)."""
        self._rows = np.arange(n)
        self._scenarios: list[Scenario] = list(scenarios)
        self._widths = (0, 0, 0, 0, 0)
        self._allocate(self._widths)
        self.set(self._rows, scenarios)

    # ------------------------------------------------------------------ storage
    def _allocate(self, widths: tuple[int, int, int, int, int]) -> None:
        """(Re)allocate the padded arrays with these widths (pieces, requests, contact events,
        motor-side and load-side disturbances); :meth:`set` then writes every row."""
        n = self.num_envs
        pieces, requests, events, motor, load = widths
        self._widths = widths
        # Piece starts (P + 1, N), padded with inf; the extra inf row is "no next start".
        self._piece_start = np.full((pieces + 1, n), math.inf)
        # Coefficients (6, N, P + 1) of Eq. (S5); column 0 is the zero reference before the
        # first piece, so the piece index is the number of starts <= t.
        self._coefficients = np.zeros((_NUM_COEFFICIENTS, n, pieces + 1))
        self._row_base = self._rows * (pieces + 1)
        # Per-step schedules are stored column-major, (width, N), for contiguous (N,) columns.
        self._request_t = np.full((requests, n), math.inf)
        self._request_level = np.zeros((requests, n), dtype=np.int64)
        self._event_t = np.full((events, n), math.inf)
        self._event_on = np.zeros((events, n), dtype=bool)
        # Disturbances per side as A sin(omega t + phase) on [start, end); a step has omega = 0
        # and phase = pi/2 (sin = 1 exactly). Padding: start = end = 0, never active.
        self._disturbance = {
            side: {
                name: np.zeros((width, n))
                for name in ("start", "end", "amplitude", "omega", "phase")
            }
            for side, width in (("motor", motor), ("load", load))
        }

    def set(self, rows: np.ndarray | Sequence[int], scenarios: Sequence[Scenario]) -> None:
        """Replace the scenarios of ``rows`` (int indices, or a boolean mask of length N).

        Reallocates (and recompiles every row) when a new scenario needs wider arrays.
        """
        rows = np.asarray(rows)
        if rows.dtype == bool:
            if rows.shape != (self.num_envs,):
                raise ValueError(f"a row mask must have shape ({self.num_envs},), got {rows.shape}")
            rows = np.flatnonzero(rows)
        rows = rows.astype(np.intp).reshape(-1)
        scenarios = list(scenarios)
        if len(rows) != len(scenarios):
            raise ValueError(
                f"set() needs one scenario per row, got {len(rows)} rows and "
                f"{len(scenarios)} scenarios"
            )
        if len(rows) and (rows.min() < 0 or rows.max() >= self.num_envs):
            raise ValueError(f"rows must be in [0, {self.num_envs - 1}], got {rows}")
        for scenario in scenarios:
            if not isinstance(scenario, Scenario):
                raise TypeError(f"ScenarioBatch holds Scenario objects, got {scenario!r}")
        for row, scenario in zip(rows, scenarios, strict=True):
            self._scenarios[row] = scenario
        compiled = {int(row): _pieces(self._scenarios[row]) for row in rows}
        needed = (
            max(len(pieces) for pieces in compiled.values()) if compiled else 0,
            max([len(s.stiffness) for s in scenarios], default=0),
            max([len(s.contact) for s in scenarios], default=0),
            max([sum(d.side == "motor" for d in s.disturbances) for s in scenarios], default=0),
            max([sum(d.side == "load" for d in s.disturbances) for s in scenarios], default=0),
        )
        if any(w > c for w, c in zip(needed, self._widths, strict=True)):
            self._allocate(tuple(max(w, c) for w, c in zip(needed, self._widths, strict=True)))
            compiled = {row: _pieces(s) for row, s in enumerate(self._scenarios)}
        for row, pieces in compiled.items():
            self._write_row(row, self._scenarios[row], pieces)
        self._update_flags()

    def _write_row(self, row: int, scenario: Scenario, pieces: list[tuple[float, ...]]) -> None:
        self.duration[row] = scenario.duration
        self.initial_level[row] = scenario.initial_level
        self.initial_contact[row] = scenario.initial_contact

        p = len(pieces)
        self._piece_start[:, row] = math.inf
        self._coefficients[:, row] = 0.0
        if p:
            table = np.array(pieces, dtype=float)
            self._piece_start[:p, row] = table[:, 0]
            self._coefficients[:, row, 1 : p + 1] = table[:, 1:].T

        r = len(scenario.stiffness)
        self._request_t[:, row] = math.inf
        self._request_t[:r, row] = [request.t for request in scenario.stiffness]
        self._request_level[:r, row] = [request.level for request in scenario.stiffness]

        e = len(scenario.contact)
        self._event_t[:, row] = math.inf
        self._event_t[:e, row] = [event.t for event in scenario.contact]
        self._event_on[:e, row] = [event.on for event in scenario.contact]

        for side, arrays in self._disturbance.items():
            for array in arrays.values():
                array[:, row] = 0.0
            own = [d for d in scenario.disturbances if d.side == side]
            for j, d in enumerate(own):
                sine = d.kind == "sine"
                omega = _TWO_PI * d.frequency if sine else 0.0
                arrays["start"][j, row] = d.t
                arrays["end"][j, row] = d.t + d.duration
                arrays["amplitude"][j, row] = d.amplitude if sine else d.value
                arrays["omega"][j, row] = omega
                arrays["phase"][j, row] = d.phase - omega * d.t if sine else math.pi / 2.0

    def _update_flags(self) -> None:
        """Which rows use which terms of Eq. (S5), and which schedule columns are in use."""
        c = self._coefficients
        self._flat = [c[i].reshape(-1) for i in range(_NUM_COEFFICIENTS)]
        self._requests_in_use = int(np.isfinite(self._request_t).any(axis=1).sum())
        self._events_in_use = int(np.isfinite(self._event_t).any(axis=1).sum())
        self._disturbance_columns = {}
        for side, arrays in self._disturbance.items():
            used = (arrays["end"] > arrays["start"]).any(axis=1)
            sine = (arrays["omega"] != 0.0).any(axis=1)
            self._disturbance_columns[side] = [
                (j, bool(sine[j])) for j in range(len(used)) if used[j]
            ]

    # ------------------------------------------------------------------ queries
    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        """The scenario of each row."""
        return tuple(self._scenarios)

    def __len__(self) -> int:
        return self.num_envs

    def _times(self, t: np.ndarray, ndim: tuple[int, ...]) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.ndim not in ndim or t.shape[0] != self.num_envs:
            shapes = " or ".join(["(N,)", "(N, k)"][d - 1] for d in ndim)
            raise ValueError(f"t must have shape {shapes} with N = {self.num_envs}, got {t.shape}")
        return t

    def reference(self, t: np.ndarray) -> np.ndarray:
        """Torque reference r(t) [Nm], same shape as ``t`` ((N,) or (N, k)).

        Row i is evaluated at the times ``t[i]`` with its own scenario, Eqs. (S1)-(S4): 0 before
        the first segment, each segment until the next one starts.
        """
        t = self._times(t, (1, 2))
        return self.reference_rows(None, t)

    def reference_rows(self, subset: np.ndarray | None, t: np.ndarray) -> np.ndarray:
        """As :meth:`reference` for the rows ``subset`` (int indices; None = all rows) only:
        ``t`` has shape (len(subset),) or (len(subset), k). Used for partial window refills."""
        t = np.asarray(t, dtype=float)
        n = self.num_envs if subset is None else len(subset)
        if t.ndim not in (1, 2) or t.shape[0] != n:
            raise ValueError(f"t must have shape ({n},) or ({n}, k), got {t.shape}")
        shape = t.shape
        t = t.reshape(n, -1)
        starts = self._piece_start if subset is None else self._piece_start[:, subset]
        row_base = self._row_base if subset is None else self._row_base[subset]
        earliest, latest = (t[:, 0], t[:, 0]) if t.shape[1] == 1 else (t.min(1), t.max(1))
        first = (starts <= earliest).sum(axis=0)
        straddled = (starts <= latest).sum(axis=0) - first
        # Which terms of Eq. (S5) the pieces that each row's times reach use.
        base = row_base + first
        slope = np.zeros(n, dtype=bool)
        wave = np.zeros(n, dtype=bool)
        sweep = np.zeros(n, dtype=bool)
        _, a1, A, _, _, b2 = self._flat
        for q in range(int(straddled.max()) + 1):
            piece = base + np.minimum(q, straddled)
            slope |= a1[piece] != 0.0
            wave |= A[piece] != 0.0
            sweep |= b2[piece] != 0.0
        # Evaluate each group of rows (in one piece or straddling; with or without a wave)
        # with only the terms it needs.
        out = None
        for steady in (True, False):
            for with_wave in (False, True):
                rows = np.flatnonzero(((straddled == 0) == steady) & (wave == with_wave))
                if rows.size == 0:
                    continue
                everything = rows.size == n
                t_rows = t if everything else t[rows]
                index = base[rows, None]
                if not steady:
                    index = index + self._count_straddled(t_rows, starts, first, straddled, rows)
                value = self._evaluate(
                    t_rows,
                    index,
                    slope=bool(slope[rows].any()),
                    wave=with_wave,
                    sweep=bool(sweep[rows].any()),
                )
                if everything:
                    return value.reshape(shape)
                if out is None:
                    out = np.empty(t.shape)
                out[rows] = value
        return out.reshape(shape)

    @staticmethod
    def _count_straddled(
        t: np.ndarray, starts: np.ndarray, first: np.ndarray, straddled: np.ndarray, rows
    ) -> np.ndarray:
        """Number of the straddled piece starts <= t, for the times ``t`` (n, k) of ``rows``."""
        count = np.zeros(t.shape, dtype=np.int8)
        first, straddled = first[rows], straddled[rows]
        no_start = starts.shape[0] - 1  # the inf row
        for q in range(int(straddled.max())):
            start = starts[np.where(q < straddled, first + q, no_start), rows]
            count += (t >= start[:, None]).view(np.int8)
        return count

    def _evaluate(
        self, t: np.ndarray, index: np.ndarray, slope: bool, wave: bool, sweep: bool
    ) -> np.ndarray:
        """Eq. (S5) at times ``t`` (n, k), with the pieces at the flat ``index`` ((n, 1): one
        piece per row, or (n, k)); the slope, wave and sweep terms only if asked for."""
        a0, a1, A, b0, b1, b2 = self._flat
        if wave:  # A sin(b_0 + b_1 t + b_2 t^2)
            if sweep:
                out = b2[index] * t
                out += b1[index]
                out *= t
            else:
                out = b1[index] * t
            out += b0[index]
            np.sin(out, out=out)
            out *= A[index]
            out += a0[index]
        else:
            out = np.empty(t.shape)
            out[...] = a0[index]
        if slope:
            out += a1[index] * t
        return out

    def requested_level(self, t: np.ndarray) -> np.ndarray:
        """Requested stiffness level of each row at ``t`` (N,): that of the last request with
        t_request <= t, else ``initial_level``. Integers, (N,)."""
        t = self._times(t, (1,))
        level = self.initial_level.copy()
        for j in range(self._requests_in_use):  # requests are in time order
            np.copyto(level, self._request_level[j], where=t >= self._request_t[j])
        return level

    def contact(self, t: np.ndarray) -> np.ndarray:
        """Contact state of each row at ``t`` (N,): that of the last event with t_event <= t,
        else ``initial_contact``. Booleans, (N,)."""
        t = self._times(t, (1,))
        on = self.initial_contact.copy()
        for j in range(self._events_in_use):  # events are in time order
            np.copyto(on, self._event_on[j], where=t >= self._event_t[j])
        return on

    def disturbance(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(d_m, d_l) [Nm] at ``t`` (N,): the sums of the motor-side and the load-side
        disturbances active at t (t_0 <= t < t_0 + duration), Eqs. (S6)-(S7). Two (N,) arrays."""
        t = self._times(t, (1,))
        out = []
        for side in ("motor", "load"):
            arrays = self._disturbance[side]
            total = np.zeros(self.num_envs)
            for j, sine in self._disturbance_columns[side]:
                active = (t >= arrays["start"][j]) & (t < arrays["end"][j])
                if sine:
                    value = arrays["omega"][j] * t
                    value += arrays["phase"][j]
                    np.sin(value, out=value)
                    value *= arrays["amplitude"][j]
                else:
                    value = arrays["amplitude"][j]
                total += value * active
            out.append(total)
        return out[0], out[1]

    def schedules_into(
        self,
        rows: np.ndarray,
        first_column: int,
        window_start: np.ndarray,
        control_period: float,
        windows: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    ) -> None:
        """:meth:`schedules_rows` of ``rows`` on the control grid, written straight into the
        window columns ``first_column`` ... of ``windows`` = (d_m, d_l, requested_level,
        contact), each (W, N), whose column c of row i is step ``window_start[i] + c``
        (:func:`dvsa_gym.kernels.fill_schedules`, one compiled pass, the same numbers)."""
        from dvsa_gym import kernels

        names = ("start", "end", "amplitude", "omega", "phase")
        sides = [tuple(self._disturbance[side][k] for k in names) for side in ("motor", "load")]
        kernels.fill_schedules(
            np.ascontiguousarray(rows, dtype=np.intp),
            int(first_column),
            window_start,
            float(control_period),
            (self.initial_level, self._request_t, self._request_level),
            (self.initial_contact, self._event_t, self._event_on),
            sides[0],
            sides[1],
            windows,
        )

    def reference_into(
        self,
        rows: np.ndarray,
        first_column: int,
        window_start: np.ndarray,
        control_period: float,
        window: np.ndarray,
    ) -> None:
        """:meth:`reference_rows` of ``rows`` on the control grid, written straight into the
        window columns ``first_column`` ... of ``window`` (W, N), whose column c of row i is
        step ``window_start[i] + c`` (:func:`dvsa_gym.kernels.fill_reference`, one compiled
        pass, the same numbers)."""
        from dvsa_gym import kernels

        kernels.fill_reference(
            np.ascontiguousarray(rows, dtype=np.intp),
            int(first_column),
            window_start,
            float(control_period),
            self._piece_start,
            self._coefficients,
            window,
        )

    def schedules_rows(
        self, subset: np.ndarray, t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(d_m, d_l, requested_level, contact) of the rows ``subset`` at times ``t``
        (len(subset), k): the per-step schedules of :meth:`disturbance`, :meth:`requested_level`
        and :meth:`contact`, sampled for a window of steps at once (same rules)."""
        subset = np.asarray(subset, dtype=np.intp)
        t = np.asarray(t, dtype=float)
        if t.ndim != 2 or t.shape[0] != subset.size:
            raise ValueError(f"t must have shape ({subset.size}, k), got {t.shape}")
        level = np.repeat(self.initial_level[subset, None], t.shape[1], axis=1)
        for j in range(self._requests_in_use):
            np.copyto(
                level,
                self._request_level[j, subset, None],
                where=t >= self._request_t[j, subset, None],
            )
        on = np.repeat(self.initial_contact[subset, None], t.shape[1], axis=1)
        for j in range(self._events_in_use):
            np.copyto(
                on, self._event_on[j, subset, None], where=t >= self._event_t[j, subset, None]
            )
        totals = []
        for side in ("motor", "load"):
            arrays = {k: v[:, subset, None] for k, v in self._disturbance[side].items()}
            total = np.zeros(t.shape)
            for j, sine in self._disturbance_columns[side]:
                active = (t >= arrays["start"][j]) & (t < arrays["end"][j])
                if not sine:
                    total += arrays["amplitude"][j] * active
                    continue
                # sin only on the rows whose sine is on in this window; a step row is
                # A sin(0 t + pi/2) = A exactly, an inactive row adds 0
                wave = (arrays["omega"][j, :, 0] != 0.0) & active.any(axis=1)
                steps = np.flatnonzero(~wave)
                wave = np.flatnonzero(wave)
                if steps.size == len(subset):
                    total += arrays["amplitude"][j] * active
                    continue
                if steps.size:
                    total[steps] += arrays["amplitude"][j, steps] * active[steps]
                value = np.sin(arrays["omega"][j, wave] * t[wave] + arrays["phase"][j, wave])
                value *= arrays["amplitude"][j, wave]
                total[wave] += value * active[wave]
            totals.append(total)
        return totals[0], totals[1], level, on


# ---------------------------------------------------------------------------------- registry
NUM_PAPER_LEVELS = 4
"""Stiffness levels of the registered scenarios (DVSAParams' ``paper`` preset, Fig. 7)."""

STEP_DURATION = 1.0
"""Length of the ``step-<L>`` scenarios [s]: Fig. 7 shows 1 s of each step response."""
PAPER_APPLICATION_DURATION = 10.0
"""Length of ``paper-application`` [s]: Fig. 8's time axis."""

LOAD_STEP_DISTURBANCE = 0.2
"""d_l [Nm] of the disturbance variants: 20 % of the 1 Nm step, 5 % of Fig. 8's 4 Nm plateau;
small beside the 10 Nm that the motor (0.5 Nm through N = 20) can put on the joint."""
MOTOR_SINE_AMPLITUDE = 0.005
"""A of d_m [Nm] of the disturbance variants: 1 % of the 0.5 Nm motor torque limit (about
0.1 Nm at the joint), like a cogging or commutation ripple."""
MOTOR_SINE_FREQUENCY = 5.0
"""f of d_m [Hz]: a tenth of the lowest free resonance (52 Hz at level 0, Eq. M7), where a torque
controller has the gain to reject it."""
STEP_DISTURBANCE_ONSET = 0.5
"""t_0 [s] of the load step in ``step-<L>-disturbance``: half-way, after the step has settled."""
PAPER_DISTURBANCE_ONSET = 2.0
"""t_0 [s] of the load step in ``paper-application-disturbance``: on the 4 Nm plateau, 2 s
after the step and 2 s before the ramp, so its rejection is seen on a constant reference."""


def _step(level: int) -> Scenario:
    return Scenario(
        name=f"step-{level}",
        duration=STEP_DURATION,
        reference=(ReferenceSegment.step(0.0, 1.0),),
        initial_level=level,
        description=f"0 -> 1 Nm step at t = 0 at stiffness level {level} (paper Fig. 7).",
    )


def _paper_application() -> Scenario:
    return Scenario(
        name="paper-application",
        duration=PAPER_APPLICATION_DURATION,
        reference=(
            ReferenceSegment.step(0.0, 4.0),
            ReferenceSegment.ramp(4.0, to=0.0, duration=1.0),
            ReferenceSegment.step(7.0, 5.0),
        ),
        stiffness=(StiffnessRequest(6.8, NUM_PAPER_LEVELS - 1),),
        initial_level=0,
        description=(
            "Paper Fig. 8: 4 Nm step at 0 s, ramp to 0 Nm over 4-5 s, request for the stiffest "
            "level at 6.8 s, 5 Nm step at 7 s."
        ),
    )


def _with_disturbance(base: Scenario, onset: float) -> Scenario:
    return base.replace(
        name=f"{base.name}-disturbance",
        disturbances=(
            Disturbance.step("load", onset, LOAD_STEP_DISTURBANCE),
            Disturbance.sine("motor", 0.0, MOTOR_SINE_AMPLITUDE, MOTOR_SINE_FREQUENCY),
        ),
        description=(
            f"{base.description} Plus a {LOAD_STEP_DISTURBANCE} Nm load-side step from "
            f"{onset} s and a {MOTOR_SINE_AMPLITUDE} Nm, {MOTOR_SINE_FREQUENCY} Hz motor-side "
            "sine throughout."
        ),
    )


def _with_contact(base: Scenario) -> Scenario:
    return base.replace(
        name=f"{base.name}-contact",
        initial_contact=True,
        description=f"{base.description} In contact with the stiff environment throughout.",
    )


def _registry() -> dict[str, Scenario]:
    bases = [(_step(level), STEP_DISTURBANCE_ONSET) for level in range(NUM_PAPER_LEVELS)]
    bases.append((_paper_application(), PAPER_DISTURBANCE_ONSET))
    scenarios = [base for base, _ in bases]
    scenarios += [_with_disturbance(base, onset) for base, onset in bases]
    scenarios += [_with_contact(base) for base, _ in bases]
    return {scenario.name: scenario for scenario in scenarios}


SCENARIOS: Mapping[str, Scenario] = types.MappingProxyType(_registry())
"""The fixed registered scenarios by name (docs/scenarios.md lists their values)."""
RANDOM_SCENARIO = "random"
"""The name of the generator: not a fixed scenario; the env draws :func:`random_scenario` with its
own ``np_random`` at every reset."""
SCENARIO_NAMES: tuple[str, ...] = (*SCENARIOS, RANDOM_SCENARIO)
"""Every name the env's ``scenario=`` accepts: the fixed ones of :data:`SCENARIOS` and
``"random"``."""


def scenario_names() -> list[str]:
    """Every name the env accepts (:data:`SCENARIO_NAMES`), ``"random"`` last."""
    return list(SCENARIO_NAMES)


# ----------------------------------------------------------------------------------- files
def load_scenario(name_or_path: str | os.PathLike | Scenario) -> Scenario:
    """A registered scenario by name, or the scenario stored in a ``.json`` file (a
    :class:`Scenario` is returned as it is).

    Raises ValueError listing the choices for an unknown name, a ValueError for ``"random"``
    (a generator, see :func:`random_scenario`), a ValueError naming the file and the field for a
    malformed file, and FileNotFoundError for a path that does not exist.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    text = os.fspath(name_or_path)
    if text in SCENARIOS:
        return SCENARIOS[text]
    if text == RANDOM_SCENARIO:
        raise ValueError(
            "'random' is a generator, not a fixed scenario: call "
            "random_scenario(rng, num_levels, duration), or pass scenario='random' to the env "
            "(which draws a new one with its np_random at every reset)"
        )
    path = Path(text)
    if not (path.suffix == ".json" or os.sep in text or "/" in text or path.exists()):
        raise ValueError(
            f"unknown scenario {text!r}; choose one of {list(SCENARIO_NAMES)} or give the path "
            "of a .json file"
        )
    if not path.is_file():
        raise FileNotFoundError(f"scenario file {text!r} does not exist")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"scenario file {text!r} is not valid JSON: {error}") from None
    try:
        return Scenario.from_dict(data)
    except ScenarioError as error:
        raise ValueError(f"scenario file {text!r}: {error}") from None


def save_scenario(scenario: Scenario, path: str | os.PathLike) -> None:
    """Write ``scenario`` as JSON (docs/scenarios.md) to ``path``, atomically: the text goes to a
    temporary file in the same folder, which then replaces ``path`` in one step (os.replace), so
    a reader never sees half a file."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"save_scenario needs a Scenario, got {scenario!r}")
    path = Path(path)
    text = json.dumps(scenario.to_dict(), indent=2, allow_nan=False) + "\n"
    descriptor, temporary = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"
    )
    try:
        with os.fdopen(descriptor, "w", encoding="utf-8") as file:
            file.write(text)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


# ------------------------------------------------------------------------------ generator
RANDOM_TORQUE_LIMIT = 5.0
"""|r| bound of random references [Nm]: the paper's largest reference (5 Nm, Fig. 8)."""
RANDOM_SINE_FREQUENCIES = (0.5, 10.0)
"""Range of random sine frequencies [Hz] (log-uniform)."""
RANDOM_CHIRP_FREQUENCIES = (0.5, 20.0)
"""Range of random chirp start and end frequencies [Hz] (log-uniform)."""
RANDOM_SEGMENTS = (2, 5)
"""Fewest and most reference segments of a random scenario."""
RANDOM_SHORTEST_SEGMENT = 0.1
"""Shortest random segment [s] (less if ``duration`` is too short for that many segments)."""
RANDOM_KIND_PROBABILITIES = {"step": 0.35, "ramp": 0.25, "sine": 0.2, "chirp": 0.2}
"""How often each reference kind is drawn."""
RANDOM_LOAD_DISTURBANCE = 0.3
"""Largest |d_l| of a random load-side disturbance [Nm] (1.5 x the registered 0.2 Nm)."""
RANDOM_MOTOR_DISTURBANCE = 0.01
"""Largest |d_m| of a random motor-side disturbance [Nm] (2 % of the 0.5 Nm motor limit)."""


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(np.exp(rng.uniform(np.log(low), np.log(high))))


def _random_segment(
    rng: np.random.Generator, kind: str, t: float, length: float
) -> ReferenceSegment:
    """One random segment of ``kind`` starting at ``t`` that lasts ``length`` seconds."""
    limit = RANDOM_TORQUE_LIMIT
    if kind == "step":
        return ReferenceSegment.step(t, float(rng.uniform(-limit, limit)))
    if kind == "ramp":
        duration = float(rng.uniform(0.2, 1.0) * length)
        return ReferenceSegment.ramp(t, to=float(rng.uniform(-limit, limit)), duration=duration)
    offset = float(rng.uniform(-0.6 * limit, 0.6 * limit))
    amplitude = float(rng.uniform(0.1, 1.0) * min(limit - abs(offset), 0.5 * limit))
    if kind == "sine":
        return ReferenceSegment.sine(
            t,
            amplitude,
            _log_uniform(rng, *RANDOM_SINE_FREQUENCIES),
            offset=offset,
            phase=float(rng.uniform(0.0, 2.0 * math.pi)),
        )
    return ReferenceSegment.chirp(
        t,
        amplitude,
        _log_uniform(rng, *RANDOM_CHIRP_FREQUENCIES),
        _log_uniform(rng, *RANDOM_CHIRP_FREQUENCIES),
        duration=float(rng.uniform(0.5, 1.0) * length),
        offset=offset,
    )


def _random_disturbance(rng: np.random.Generator, side: str, duration: float) -> Disturbance:
    bound = RANDOM_MOTOR_DISTURBANCE if side == "motor" else RANDOM_LOAD_DISTURBANCE
    onset = float(rng.uniform(0.0, 0.8 * duration))
    length = math.inf if rng.random() < 0.5 else float(rng.uniform(0.1, 0.5) * duration)
    if rng.random() < 0.5:
        return Disturbance.step(side, onset, float(rng.uniform(-bound, bound)), length)
    band = (1.0, 20.0) if side == "motor" else (0.5, 5.0)
    return Disturbance.sine(
        side,
        onset,
        float(rng.uniform(0.2, 1.0) * bound),
        _log_uniform(rng, *band),
        phase=float(rng.uniform(0.0, 2.0 * math.pi)),
        duration=length,
    )


def random_scenario(
    rng: np.random.Generator, num_levels: int = NUM_PAPER_LEVELS, duration: float = 2.0
) -> Scenario:
    """Draw a training scenario (docs/scenarios.md, "The random generator"), using only ``rng``.

    - reference: 2-5 segments; the first starts at 0, the others at times that split
      ``duration`` by a flat Dirichlet draw; kinds step/ramp/sine/chirp with probabilities
      0.35/0.25/0.2/0.2; |r| <= 5 Nm; sine 0.5-10 Hz, chirp 0.5-20 Hz (log-uniform);
    - initial level uniform over the levels, then 0-2 requests at uniform times in
      [0.1, 0.9] ``duration``, each for a level other than the one requested before;
    - contact at reset with probability 0.5, toggled once in [0.2, 0.8] ``duration`` with
      probability 0.3;
    - disturbances: none with probability 0.3, else a motor-side one, a load-side one or both
      (equally likely), each a step or a sine, until the end or for 10-50 % of ``duration``.

    Args:
        rng: the only source of randomness (the env's ``np_random``).
        num_levels: number of stiffness levels, >= 1.
        duration: episode length [s], > 0.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {rng!r}")
    num_levels = _integer("num_levels", num_levels)
    if num_levels < 1:
        raise ValueError(f"num_levels must be >= 1, got {num_levels}")
    duration = _positive("duration", duration)

    count = int(rng.integers(RANDOM_SEGMENTS[0], RANDOM_SEGMENTS[1] + 1))
    shortest = min(RANDOM_SHORTEST_SEGMENT, duration / (2 * count))
    lengths = shortest + rng.dirichlet(np.ones(count)) * (duration - count * shortest)
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    kinds = rng.choice(
        list(RANDOM_KIND_PROBABILITIES), size=count, p=list(RANDOM_KIND_PROBABILITIES.values())
    )
    reference = tuple(
        _random_segment(rng, str(kind), float(start), float(length))
        for kind, start, length in zip(kinds, starts, lengths, strict=True)
    )

    initial_level = int(rng.integers(num_levels))
    requests = []
    if num_levels > 1:
        times = np.sort(rng.uniform(0.1, 0.9, size=int(rng.integers(0, 3)))) * duration
        level = initial_level
        for t in times:
            level = int((level + rng.integers(1, num_levels)) % num_levels)
            requests.append(StiffnessRequest(float(t), level))

    initial_contact = bool(rng.random() < 0.5)
    contact = ()
    if rng.random() < 0.3:
        contact = (ContactEvent(float(rng.uniform(0.2, 0.8) * duration), not initial_contact),)

    disturbances = ()
    if rng.random() >= 0.3:
        sides = [("motor",), ("load",), ("motor", "load")][int(rng.integers(3))]
        disturbances = tuple(_random_disturbance(rng, side, duration) for side in sides)

    return Scenario(
        name=RANDOM_SCENARIO,
        duration=duration,
        reference=reference,
        stiffness=tuple(requests),
        initial_level=initial_level,
        contact=contact,
        initial_contact=initial_contact,
        disturbances=disturbances,
        description="Drawn by random_scenario (docs/scenarios.md).",
    )
