"""The residual task's configuration, and the model folder's ``config.json`` that records it."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.classical import CONTROLLER_NAMES
from agents.residual.features import feature_names
from dvsa_gym.files import atomic_write_text
from dvsa_gym.params import DVSAParams
from dvsa_gym.task import TaskConfig

NUM_LEVELS = DVSAParams().num_levels
"""Stiffness levels of the actuator: ``level_scales`` holds one value per level."""
BASES = (*CONTROLLER_NAMES, "none")
"""Base controllers a residual can sit on; ``none`` is pure RL on the same task."""
YARDSTICK_FOR_PURE_RL = "drc-i"
"""The controller that pure RL (``base="none"``) is compared with: DRC-I, the default base."""


def yardstick_base(base: str) -> str:
    """The controller the ratios of Eq. (RL5) and of the seed tables divide by: the base itself,
    or :data:`YARDSTICK_FOR_PURE_RL` for pure RL."""
    return YARDSTICK_FOR_PURE_RL if base == "none" else base


ESTIMATING_BASE = "arc"
"""The base controller whose adapted estimates ``observe_estimates`` shows (Eq. RL12)."""

HOLD_CHANGE_WINDOW = 0.05
"""T_c [s] of Eq. (RL8): how long after a move ends a_applied's change is bounded (the 10-50 ms
after a move where the rate-limited residual slews and costs steps 1.5x `arc`'s error;
docs/residual.md)."""

HOLD_CHANGE_ANCHORS = ("value", "zero", "zero-on-reversal")
"""Centres of Eq. (RL8)'s band (``ResidualConfig.hold_change_anchor``; docs/residual.md)."""

DEPLOY_FIELDS = ("hold_change_anchor",)
"""Fields of :class:`ResidualConfig` that a model folder may set for inference apart from
training (``config.json``'s ``deploy``, :func:`deployed`): they act only in the shaper between the
network's action and the applied residual (Eq. RL8′), so the network's inputs keep their layout
and meaning (docs/residual.md, "Deployment")."""

CONFIG_FILE = "config.json"
MODEL_FILE = "model.zip"


FIELDS_ADDED_LATER: dict[str, Any] = {
    "preview": True,
    "overshoot_penalty": 0.0,
    "level_scales": [],
    "overshoot_guard": None,
    "hold_scale": None,
    "hold_scale_per_nm": None,
    "hold_rate_limit": None,
    "hold_rate_limit_per_nm": None,
    "hold_change_limit_per_nm": None,
    "observe_applied": False,
    "observe_noise": False,
    "observe_estimates": False,
    "observe_history": False,
    "bumpless_start": False,
    "hold_change_anchor": "value",
}
"""Fields of :class:`ResidualConfig` added after model files were written, with the value that
such files had in effect: a task record leaves a field out at that value
(:func:`agents.residual.modelfile.task_record`), so those files still load and resume."""
OPTIONAL_SIGNATURE_FIELDS = (
    "level_scales",
    "hold_scale",
    "hold_scale_per_nm",
    "hold_rate_limit",
    "hold_rate_limit_per_nm",
    "hold_change_limit_per_nm",
    "overshoot_guard",
    "observe_applied",
    "observe_noise",
    "observe_estimates",
    "observe_history",
    "bumpless_start",
    "hold_change_anchor",
)
"""Fields added later that change what an action does or what an observation entry means: in
the signature when not at their earlier value."""


def json_value(value: Any) -> Any:
    """``value`` as JSON gives it back (a tuple as a list)."""
    return json.loads(json.dumps(value))


def _check_optional(
    name: str, value: Any, low: float, high: float, allowed: str, open_low: bool = False
) -> None:
    """ValueError unless ``value`` is None or a finite number in [low, high] ((low, high]
    with ``open_low``), naming the field and ``allowed``."""
    if value is None:
        return
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and (low < value if open_low else low <= value) and value <= high):
        raise ValueError(f"{name} must be None (off) or {allowed}, got {value!r}")


@dataclass(frozen=True)
class ResidualConfig:
    """Everything that defines the residual task; saved next to a trained model.

    Attributes:
        base: base controller name (``drc-i``, ``drc``, ``gs``, ``pid``) or ``none``.
        residual_scale: s of Eq. (RL1), fraction of the motor torque limit; ``none`` uses 1.
        hold_scale: s of Eq. (RL1) while the observed reference is held after a move (the move
            tracker of Eq. RL7), in (0, 1]; None = the same s as otherwise, the default.
        hold_scale_per_nm: k [1/Nm]: while the observed reference is held after a move of
            height h, s of Eq. (RL1) is at most k h, so a small step gets a small residual;
            None = off, the default.
        hold_rate_limit: R: while the observed reference is held after a move, and in the first
            period of a move (a step), a_applied changes by at most R per control period;
            None = off, the default.
        hold_rate_limit_per_nm: k_R [1/Nm]: the same limit sized to the move, R = k_R h (h the
            height of the move held, or of the step in its first period), at most
            ``hold_rate_limit`` when both are set; None = off, the default.
        hold_change_limit_per_nm: C [1/Nm], Eq. (RL8): for :data:`HOLD_CHANGE_WINDOW` s after
            a move of height h ends, a_applied stays within C h of its value when the hold
            began; None = off, the default.
        hold_change_anchor: where Eq. (RL8)'s band is centred when a hold begins: ``value``
            (a_applied then, the default), ``zero`` (0, Eq. RL8′: the hold value of the
            operating point before the move is not carried into the new one), or
            ``zero-on-reversal`` (0 where the move takes the reference through zero, a_applied
            otherwise).
        observe_applied: entry 17 of Eq. (RL2) is a_applied of the last control period (what
            the shapers let through) instead of the agent's last action; off by default.
        observe_noise: the observation ends with the noise estimate of Eq. (RL9), the sensor
            noise measured on the deflection reading (the policy cannot see a noise level in
            one reading); off by default.
        observe_estimates: the observation ends with ``arc``'s adapted parameter estimates,
            Eq. (RL12), each as (estimate - initial) / projection range (the plant as the base
            has identified it so far); needs base ``arc``; off by default.
        observe_history: the observation ends with the torque error and the base command as
            they were 1 to 128 control periods ago, Eq. (RL13) (a memory of the readings, in
            which a plant's response or a noise level shows); off by default.
        bumpless_start: Eq. (RL14): a_applied is 0 until the observed reference first moves
            from 0 Nm in the episode, so the base alone holds the joint at rest before the
            first move (the residual starts bumplessly, as the base's prefilter does); off by
            default.
        level_scales: s of Eq. (RL1) per stiffness level (one value per level, each in (0, 1]),
            chosen by the measured level; () = ``residual_scale`` at every level, the default.
        residual_penalty: c_a of Eq. (RL3), the weight of -c_a a^2 in the agent's reward.
        overshoot_penalty: c_o of Eq. (RL3), the weight of the overshoot cost o of Eq. (RL6) in
            the agent's reward (the true torque past a held reference, in the direction of the
            reference's last move, relative to that move's size); 0 = off, the default.
        switch_gate: while the base supervisor is in its SWITCH phase, the applied residual
            of Eq. (RL1) stays at its value from before the switch (the flexure is being
            reconfigured and the beam must stay undeflected); off by default.
        residual_highpass: tau_h [s] of Eq. (RL4), the high-pass on the residual; 0 = off.
        overshoot_guard: g of Eq. (RL7), a fraction of the reference's last move (>= 0): while
            the observed reference is held after a move and the measured torque is within g h
            of it or past it, a residual that pushes on is 0; None = off, the default.
        preview: whether the agent sees the reference preview (entries 1-4 of Eq. RL2, the
            reference 1-20 ms ahead minus now); False sets those entries to 0, so the residual
            reacts to a reference change only once it has happened (the base controller still
            gets the preview it uses). On by default.
        decision_period: seconds between agent decisions, a multiple of the control period.
        scenario, nonidealities, control_period, random_duration: the task (TaskConfig).
    """

    base: str = "drc-i"
    residual_scale: float = 0.2
    level_scales: tuple[float, ...] = ()
    hold_scale: float | None = None
    hold_scale_per_nm: float | None = None
    hold_rate_limit: float | None = None
    hold_rate_limit_per_nm: float | None = None
    hold_change_limit_per_nm: float | None = None
    observe_applied: bool = False
    observe_noise: bool = False
    observe_estimates: bool = False
    observe_history: bool = False
    bumpless_start: bool = False
    hold_change_anchor: str = "value"
    residual_penalty: float = 0.0
    overshoot_penalty: float = 0.0
    switch_gate: bool = False
    residual_highpass: float = 0.0
    overshoot_guard: float | None = None
    preview: bool = True
    decision_period: float = 1e-4
    scenario: str = "random"
    nonidealities: str = "training"
    control_period: float = 1e-4
    random_duration: float = 2.0

    def __post_init__(self) -> None:
        if self.base not in BASES:
            raise ValueError(f"base must be one of {list(BASES)}, got {self.base!r}")
        if not isinstance(self.switch_gate, bool):
            raise ValueError(f"switch_gate must be True or False, got {self.switch_gate!r}")
        if not isinstance(self.observe_applied, bool):
            raise ValueError(f"observe_applied must be True or False, got {self.observe_applied!r}")
        if not isinstance(self.observe_noise, bool):
            raise ValueError(f"observe_noise must be True or False, got {self.observe_noise!r}")
        if not isinstance(self.observe_estimates, bool):
            raise ValueError(
                f"observe_estimates must be True or False, got {self.observe_estimates!r}"
            )
        if not isinstance(self.bumpless_start, bool):
            raise ValueError(f"bumpless_start must be True or False, got {self.bumpless_start!r}")
        if self.hold_change_anchor not in HOLD_CHANGE_ANCHORS:
            raise ValueError(
                f"hold_change_anchor must be one of {list(HOLD_CHANGE_ANCHORS)}, "
                f"got {self.hold_change_anchor!r}"
            )
        if not isinstance(self.observe_history, bool):
            raise ValueError(f"observe_history must be True or False, got {self.observe_history!r}")
        if self.observe_estimates and self.base != ESTIMATING_BASE:
            raise ValueError(
                f"observe_estimates needs base {ESTIMATING_BASE!r} (the controller that adapts "
                f"a parameter estimate), got base {self.base!r}"
            )
        if not isinstance(self.preview, bool):
            raise ValueError(f"preview must be True or False, got {self.preview!r}")
        if not (math.isfinite(self.residual_penalty) and self.residual_penalty >= 0.0):
            raise ValueError(f"residual_penalty must be >= 0, got {self.residual_penalty!r}")
        if not (math.isfinite(self.overshoot_penalty) and self.overshoot_penalty >= 0.0):
            raise ValueError(f"overshoot_penalty must be >= 0, got {self.overshoot_penalty!r}")
        tau_h = self.residual_highpass
        if not (math.isfinite(tau_h) and (tau_h == 0.0 or tau_h >= self.control_period)):
            raise ValueError(
                f"residual_highpass must be 0 (off) or >= control_period "
                f"({self.control_period!r} s), got {tau_h!r}"
            )
        _check_optional("overshoot_guard", self.overshoot_guard, 0.0, 1.0, "in [0, 1]")
        if not (0.0 < self.residual_scale <= 1.0):
            raise ValueError(f"residual_scale must be in (0, 1], got {self.residual_scale!r}")
        try:
            scales = tuple(float(s) for s in self.level_scales)
        except (TypeError, ValueError):
            raise ValueError(
                f"level_scales must be a list of numbers, got {self.level_scales!r}"
            ) from None
        object.__setattr__(self, "level_scales", scales)
        if scales and (len(scales) != NUM_LEVELS or not all(0.0 < s <= 1.0 for s in scales)):
            raise ValueError(
                f"level_scales must be empty or hold {NUM_LEVELS} values in (0, 1], one per "
                f"stiffness level, got {list(scales)!r}"
            )
        _check_optional("hold_scale", self.hold_scale, 0.0, 1.0, "in (0, 1]", open_low=True)
        _check_optional("hold_scale_per_nm", self.hold_scale_per_nm, 0.0, math.inf, "> 0", True)
        _check_optional("hold_rate_limit", self.hold_rate_limit, 0.0, 2.0, "in (0, 2]", True)
        _check_optional(
            "hold_rate_limit_per_nm", self.hold_rate_limit_per_nm, 0.0, math.inf, "> 0", True
        )
        _check_optional(
            "hold_change_limit_per_nm", self.hold_change_limit_per_nm, 0.0, math.inf, "> 0", True
        )
        hold, per_nm = self.hold_scale, self.hold_scale_per_nm
        named = (("level_scales", scales), ("hold_scale", hold), ("hold_scale_per_nm", per_nm))
        for name, value in named:
            if value not in ((), None) and self.base == "none":
                raise ValueError(f"{name} needs a base controller (pure RL uses s = 1)")
        k = self.decision_period / self.control_period
        if not (k >= 1 and math.isclose(k, round(k), rel_tol=1e-9)):
            raise ValueError(
                f"decision_period ({self.decision_period!r} s) must be a positive multiple of "
                f"control_period ({self.control_period!r} s)"
            )

    @property
    def substeps(self) -> int:
        """Control periods per agent decision."""
        return round(self.decision_period / self.control_period)

    @property
    def scale(self) -> float:
        """Effective s of Eq. (RL1) (at every level; see :meth:`scales`)."""
        return 1.0 if self.base == "none" else self.residual_scale

    @property
    def scale_varies(self) -> bool:
        """Whether s of Eq. (RL1) differs between rows (:meth:`scales`)."""
        return bool(self.level_scales) or self.scales_holds

    @property
    def tracks_holds(self) -> bool:
        """Whether the residual's shaping or scale depends on the reference's last move."""
        return (
            self.hold_scale is not None
            or self.hold_scale_per_nm is not None
            or self.overshoot_guard is not None
            or self.rate_limited
            or self.hold_change_limit_per_nm is not None
        )

    @property
    def rate_limited(self) -> bool:
        """Whether a_applied's change is bounded in holds and at steps (either rate limit)."""
        return self.hold_rate_limit is not None or self.hold_rate_limit_per_nm is not None

    def rate_limits(self, height: np.ndarray) -> np.ndarray | float:
        """R per row for moves of ``height`` h (N,) [Nm]: ``hold_rate_limit``, and at most
        ``hold_rate_limit_per_nm`` h (docs/residual.md, "Optional hold rate limit")."""
        limit = math.inf if self.hold_rate_limit is None else self.hold_rate_limit
        if self.hold_rate_limit_per_nm is None:
            return limit
        return np.minimum(limit, self.hold_rate_limit_per_nm * np.asarray(height))

    def scales(
        self,
        level: np.ndarray,
        held: np.ndarray | None = None,
        height: np.ndarray | None = None,
    ) -> np.ndarray | float:
        """s of Eq. (RL1) for rows at the measured stiffness ``level`` (N,): ``level_scales``
        of the level (rounded, clipped to the levels), else :attr:`scale`; in the rows ``held``
        (N,) after a move of ``height`` h (N,), ``hold_scale`` instead, and at most
        ``hold_scale_per_nm`` h."""
        if not self.scale_varies:
            return self.scale
        if self.level_scales:
            index = np.clip(np.rint(level), 0, NUM_LEVELS - 1).astype(np.intp)
            out = np.asarray(self.level_scales)[index]
        else:
            out = np.full(np.shape(level), self.scale)
        if held is None:
            return out
        if self.hold_scale is not None:
            out = np.where(held, self.hold_scale, out)
        if self.hold_scale_per_nm is not None:
            out = np.where(held, np.minimum(out, self.hold_scale_per_nm * height), out)
        return out

    @property
    def scales_holds(self) -> bool:
        """Whether s of Eq. (RL1) is another one while the reference is held after a move."""
        return self.hold_scale is not None or self.hold_scale_per_nm is not None

    def task_config(self) -> TaskConfig:
        return TaskConfig(
            scenario=self.scenario,
            nonidealities=self.nonidealities,
            control_period=self.control_period,
            random_duration=self.random_duration,
        )

    def env_signature(self) -> dict[str, Any]:
        """The fields a model depends on: a model is refused for any other signature."""
        set_only = {  # in the signature only when set, so earlier model files still match
            key: value
            for key in OPTIONAL_SIGNATURE_FIELDS
            if (value := json_value(getattr(self, key))) != FIELDS_ADDED_LATER[key]
        }
        return {
            "base": self.base,
            "residual_scale": self.residual_scale,
            "switch_gate": self.switch_gate,
            "residual_highpass": self.residual_highpass,
            **set_only,
            "decision_period": self.decision_period,
            "control_period": self.control_period,
            "observation": feature_names(self),
        }


def differences(expected: Any, found: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """(field, expected, found) for every leaf where two JSON values differ; a field is a dotted
    path (``residual.base``)."""
    if isinstance(expected, dict) and isinstance(found, dict):
        out = []
        for key in sorted(set(expected) | set(found), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in found:
                out.append((name, expected[key], "<missing>"))
            elif key not in expected:
                out.append((name, "<missing>", found[key]))
            else:
                out += differences(expected[key], found[key], name)
        return out
    if expected != found:
        return [(prefix, expected, found)]
    return []


def describe_differences(diffs: list[tuple[str, Any, Any]], left: str, right: str) -> str:
    """``field is X in <left>, Y in <right>`` for each difference (the first three)."""
    parts = [f"{name} is {a!r} in {left}, {b!r} in {right}" for name, a, b in diffs[:3]]
    more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
    return "; ".join(parts) + more


def deployed(config: ResidualConfig, deploy: Any, where: str) -> ResidualConfig:
    """``config`` with the inference-only fields of ``deploy`` (a dict of
    :data:`DEPLOY_FIELDS`; None or empty: ``config`` itself). ValueError names ``where``, the
    field and what it allows."""
    if deploy is None:
        return config
    if not isinstance(deploy, dict):
        raise ValueError(f"{where}: field deploy must be an object, got {deploy!r}")
    for name in deploy:
        if name not in DEPLOY_FIELDS:
            raise ValueError(
                f"{where}: field deploy.{name} cannot be set apart from training; the fields "
                f"that can are {list(DEPLOY_FIELDS)}"
            )
    try:
        return dataclasses.replace(config, **deploy)
    except ValueError as error:
        raise ValueError(f"{where}: field deploy: {error}") from None


def save_config(directory: Path, config: ResidualConfig, extra: dict[str, Any]) -> None:
    """Write ``config.json`` atomically: the residual task, its signature and run metadata."""
    data = {"residual": dataclasses.asdict(config), "signature": config.env_signature(), **extra}
    atomic_write_text(directory / CONFIG_FILE, json.dumps(data, indent=2, default=str) + "\n")


def load_config(directory: str | Path) -> dict[str, Any]:
    """Read and check ``config.json`` of a model folder; ValueError names what is wrong."""
    directory = Path(directory)
    path = directory / CONFIG_FILE if directory.is_dir() else directory.parent / CONFIG_FILE
    if not path.is_file():
        raise ValueError(f"model config {str(path)!r} does not exist (expected next to the model)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        config = ResidualConfig(**data["residual"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"model config {str(path)!r} is corrupt: {error}") from None
    diffs = differences(json.loads(json.dumps(config.env_signature())), data.get("signature"))
    if diffs:
        raise ValueError(
            f"model config {str(path)!r} was written for another env configuration: "
            + describe_differences(
                [(f"signature.{n}" if n else "signature", a, b) for n, a, b in diffs],
                "the signature of its residual config",
                "its signature",
            )
        )
    data["config"] = config
    return data
