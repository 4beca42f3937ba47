"""The scenario schema: frozen dataclasses for the reference segments (Eqs. S1-S4 of
``docs/scenarios.md``), stiffness requests, contact events, disturbances (Eqs. S6-S7) and the
:class:`Scenario` itself, each with its JSON dict round trip (``from_dict`` / ``to_dict``)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

from dvsa_gym.scenarios.fields import (
    ScenarioError,
    _boolean,
    _check_unused,
    _choice,
    _get,
    _integer,
    _list_of,
    _non_negative,
    _number,
    _positive,
    _refuse_unknown,
    _require_mapping,
    _set,
)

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
