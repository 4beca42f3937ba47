"""Physical parameters of the DVSA joint, in SI units.

Every constant lives in exactly one field of :class:`DVSAParams`, with its unit and its source
next to it. The choices behind the ``paper`` preset (Table 2's swapped labels, the level set, the
contact environment, the motor torque limit) are derived in ``docs/model.md`` ("Parameter
decisions"). Degrees are converted to radians here, at the edge, and nowhere else.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

DEG = math.pi / 180.0
"""One degree in radians (unit conversion used only at the edges)."""

PAPER_STIFFNESS_MIN = 3.61 * 180.0 / math.pi
"""Table 1, lower end of the stiffness range: 3.61 Nm/deg, all four branches off [Nm/rad]."""
PAPER_STIFFNESS_MAX = 650.31 * 180.0 / math.pi
"""Table 1, upper end of the stiffness range: 650.31 Nm/deg, all four branches on [Nm/rad]."""
NUM_BRANCHES = 4
"""Sec. 2.1: the flexure frame has four parallel-beam branches, each "on" or "off"."""


MAX_SWITCH_STAGES = 1000
"""Upper bound of ``DVSAParams.switch_stages``."""

PARAM_RANGES: dict[str, tuple[float, float, bool]] = {
    # field: (low, high, low end open), SI units. A generous band around the ``paper`` preset:
    # wide enough for any joint of this kind (and for +/-40 % mismatch studies), narrow enough
    # that the exact discretization (Eq. M4) and the float32 observation stay finite.
    "motor_inertia": (1e-8, 1e-2, False),  # kg m^2; paper 5.25e-6
    "load_inertia": (1e-5, 10.0, False),  # kg m^2; paper 0.0225
    "motor_damping": (0.0, 1e-2, False),  # Nm s/rad; paper 4.5356e-6
    "load_damping": (0.0, 100.0, False),  # Nm s/rad; paper 0.4697
    "gear_ratio": (1.0, 1000.0, False),  # -; paper 20
    "branch_stiffness_off": (1e-2, 1e6, False),  # Nm/rad per branch; paper 51.7
    "branch_stiffness_on": (1e-2, 1e6, False),  # Nm/rad per branch; paper 9315
    "env_inertia": (0.0, 10.0, False),  # kg m^2; paper 0
    "env_damping_ratio": (0.0, 1000.0, False),  # -; paper 5
    "env_stiffness": (0.0, 1e9, False),  # Nm/rad; paper 200 (1e9: a rigid wall)
    "motor_torque_limit": (0.0, 100.0, True),  # Nm; ours 0.5
    "motor_no_load_speed": (1.0, 1e5, False),  # rad/s; ours 600 (tau_max / w_0 <= 100 Nm s/rad)
    "deflection_limit": (0.0, math.pi / 2, True),  # rad; paper 11.46 deg
    "joint_torque_limit": (0.0, 1e5, True),  # Nm; ours 41.4 (docs/model.md)
    "switch_duration": (1e-3, 10.0, False),  # s; paper 0.1
    "switch_deflection_threshold": (0.0, math.pi / 2, True),  # rad; ours 0.05 deg
}
"""Allowed range of each scalar :class:`DVSAParams` field: (low, high, whether low itself is
excluded). ``docs/model.md`` ("Parameter ranges") lists them; a value outside raises
``ValueError`` naming the field, the value and the range."""


def _is_number(value: object) -> bool:
    """A real number (int or float, not bool) that is finite."""
    return (
        isinstance(value, int | float | np.integer | np.floating)
        and not isinstance(value, bool | np.bool_)
        and math.isfinite(value)
    )


def _check_range(field: str, value: object, low: float, high: float, low_open: bool) -> None:
    """Raise ValueError naming ``field`` unless ``value`` is a finite number in the range."""
    inside = _is_number(value) and (low < value if low_open else low <= value) and value <= high
    if not inside:
        bracket = "(" if low_open else "["
        raise ValueError(
            f"{field} must be a finite number in {bracket}{low:g}, {high:g}], got {value!r}"
        )


@dataclass(frozen=True)
class DVSAParams:
    """Parameters of the two-mass DVSA model (docs/model.md, Eqs. M1-M3).

    All fields are SI: kg m^2, Nm s/rad, Nm/rad, Nm, rad, s. Each field names its source.
    """

    motor_inertia: float = 5.25e-6
    """J_m [kg m^2], rotor inertia on the motor side of the gearbox. Table 2 (labelled J_m)."""
    load_inertia: float = 0.0225
    """J_l [kg m^2], load-side inertia. Table 2 (value labelled J_l)."""
    motor_damping: float = 4.5356e-6
    """B_m [Nm s/rad], motor-side viscous friction. Table 2 lists 4.5356e-6 as "B_l"; we assign it
    to the motor because J_m/B_m = 1.16 s is a plausible motor time constant while
    5.25e-6/0.4697 = 11 us is not (docs/model.md, decision D1)."""
    load_damping: float = 0.4697
    """B_l [Nm s/rad], load-side viscous friction (J_l/B_l = 48 ms). Table 2, swapped label (D1)."""
    gear_ratio: float = 20.0
    """N [-], reduction ratio motor -> flexure. Table 2."""
    branch_stiffness_off: float = PAPER_STIFFNESS_MIN / NUM_BRANCHES
    """k_off [Nm/rad], one branch with its block out: 3.61/4 Nm/deg (Table 1, Eq. 1, identical
    branches assumed, D2)."""
    branch_stiffness_on: float = PAPER_STIFFNESS_MAX / NUM_BRANCHES
    """k_on [Nm/rad], one branch with its block in: 650.31/4 Nm/deg (Table 1, Eq. 1, D2)."""
    branches_on_per_level: tuple[int, ...] = (0, 1, 2, 4)
    """Number of branches "on" at each stiffness level, lowest first. Four levels as in the paper
    (Fig. 7); of the five sums that four on/off branches allow we drop three-on, so that the
    three upper levels double in stiffness (165, 327, 650 Nm/deg), D2."""
    level_stiffness_scale: tuple[float, ...] = ()
    """Optional per-level multiplicative stiffness factors (used by parameter randomization and
    mismatch studies); empty means all 1.0."""
    env_inertia: float = 0.0
    """J_e [kg m^2], environment inertia in contact. Sec. 3.2: J_e = 0."""
    env_damping_ratio: float = 5.0
    """B_e / B_l [-] in contact. Sec. 3.2 and Sec. 5: B_e = 5 B_l."""
    env_stiffness: float = 200.0
    """K_e [Nm/rad], environment stiffness in contact. Sec. 3.2 gives K_e = 200; Sec. 5's
    "k_n = 10k" would tie the environment to the actuator's own level, so we keep 200 (D3)."""
    motor_torque_limit: float = 0.5
    """tau_max [Nm], peak motor torque (motor side). Not in the paper; our choice (D4): twice the
    0.25 Nm that the paper's largest reference (5 Nm at the joint, N = 20) needs in steady state."""
    motor_no_load_speed: float = 600.0
    """omega_0 [rad/s], motor speed at which available torque falls to zero (torque-speed line,
    used only when motor saturation is on). Our choice (D4), typical of a small BLDC motor."""
    deflection_limit: float = 11.46 * DEG
    """|z_1| limit [rad], mechanical range of deflection. Table 1: 0 to 11.46 deg."""
    joint_torque_limit: float = PAPER_STIFFNESS_MIN * 11.46 * DEG
    """|tau| rating [Nm] of the flexure and the parts in its torque path (lever pins, output
    shaft), the same at every level: 41.4 Nm = 3.61 Nm/deg x 11.46 deg, the torque at the end of
    Table 1's deflection range at the softest level, the one the frame is designed to reach. Not
    in the paper; our argument (docs/model.md, "Joint torque rating"): inserting the blocks
    stiffens the beams but does not strengthen the pins and shaft, so a stiff level must not
    carry more torque than the soft one is built for. Without it the deflection limit alone
    allowed 7452 Nm at level 3."""
    switch_duration: float = 0.1
    """T_sw [s], time for a stiffness change (block in or out). Sec. 2.1 and Table 1."""
    switch_deflection_threshold: float = 0.05 * DEG
    """|z_1| [rad] below which a switch may start; above it the loaded beam pinches the block.
    Our choice (D5): 0.05 deg, i.e. 0.18 Nm at the softest and 32 Nm at the stiffest level."""
    switch_stages: int = 10
    """Number of piecewise-constant stiffness stages during a switch (D5)."""

    def __post_init__(self) -> None:
        for name, (low, high, low_open) in PARAM_RANGES.items():
            _check_range(f"DVSAParams.{name}", getattr(self, name), low, high, low_open)
        levels = self.branches_on_per_level
        if (
            not isinstance(levels, tuple)
            or len(levels) < 1
            or any(not isinstance(n, int) or not 0 <= n <= NUM_BRANCHES for n in levels)
        ):
            raise ValueError(
                "DVSAParams.branches_on_per_level must be a non-empty tuple of ints in "
                f"[0, {NUM_BRANCHES}], got {levels!r}"
            )
        if list(levels) != sorted(set(levels)):
            raise ValueError(
                f"DVSAParams.branches_on_per_level must be strictly increasing, got {levels!r}"
            )
        scale = self.level_stiffness_scale
        if not isinstance(scale, tuple) or (
            scale
            and (
                len(scale) != len(levels)
                or any(not (_is_number(s) and 0.01 <= s <= 100.0) for s in scale)
            )
        ):
            raise ValueError(
                "DVSAParams.level_stiffness_scale must be an empty tuple or hold one factor in "
                f"[0.01, 100] per level ({len(levels)}), got {scale!r}"
            )
        if not (
            isinstance(self.switch_stages, int)
            and not isinstance(self.switch_stages, bool)
            and 1 <= self.switch_stages <= MAX_SWITCH_STAGES
        ):
            raise ValueError(
                f"DVSAParams.switch_stages must be an int in [1, {MAX_SWITCH_STAGES}], got "
                f"{self.switch_stages!r}"
            )
        if self.switch_deflection_threshold > self.deflection_limit:
            raise ValueError(
                "DVSAParams.switch_deflection_threshold must be <= deflection_limit "
                f"({self.deflection_limit!r} rad), got {self.switch_deflection_threshold!r}"
            )
        if self.branch_stiffness_on < self.branch_stiffness_off:
            raise ValueError(
                "DVSAParams.branch_stiffness_on must be >= branch_stiffness_off, got "
                f"{self.branch_stiffness_on} < {self.branch_stiffness_off}"
            )

    @property
    def num_levels(self) -> int:
        """Number of discrete stiffness levels."""
        return len(self.branches_on_per_level)

    @property
    def level_stiffness(self) -> tuple[float, ...]:
        """K of each level [Nm/rad], Eq. (1): K = sum_i K_i over the four branches."""
        scale = self.level_stiffness_scale or (1.0,) * self.num_levels
        return tuple(
            s * (n * self.branch_stiffness_on + (NUM_BRANCHES - n) * self.branch_stiffness_off)
            for n, s in zip(self.branches_on_per_level, scale, strict=True)
        )

    @property
    def env_damping(self) -> float:
        """B_e [Nm s/rad] in contact: env_damping_ratio * B_l (Sec. 3.2)."""
        return self.env_damping_ratio * self.load_damping

    def resonance_frequency(self, level: int, contact: bool = False) -> float:
        """Undamped two-mass resonance of a level [Hz] (docs/model.md, Eq. M7)."""
        stiffness = self.level_stiffness[level]
        load = self.load_inertia + (self.env_inertia if contact else 0.0)
        reflected_motor = self.gear_ratio**2 * self.motor_inertia
        if contact:
            # Locked-load limit of the contact case is handled by the full eigenvalue problem;
            # this closed form is for the free case only.
            raise ValueError("resonance_frequency closed form is for contact=False only")
        omega = math.sqrt(stiffness * (1.0 / load + 1.0 / reflected_motor))
        return omega / (2.0 * math.pi)

    def replace(self, **changes: object) -> DVSAParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, DVSAParams] = {"paper": DVSAParams()}
"""Named parameter sets. ``paper``: Tables 1 and 2 with decisions D1-D5 of docs/model.md."""


def preset(name: str) -> DVSAParams:
    """The named parameter preset; raises ValueError listing the choices for an unknown name."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(
            f"unknown parameter preset {name!r}; choose one of {sorted(PRESETS)}"
        ) from None


NONIDEALITY_RANGES: dict[str, tuple[float, float, bool]] = {
    # field: (low, high, low end open); 0 disables an effect. Upper ends: far beyond any sensor
    # or friction of a joint of this kind (docs/model.md, "Parameter ranges").
    "coulomb_friction": (0.0, 10.0, False),  # Nm; ours 0.005
    "friction_smoothing_speed": (0.0, 1e4, True),  # rad/s; ours 0.5
    "deflection_noise_std": (0.0, 0.1, False),  # rad; ours 2e-6
    "deflection_resolution": (0.0, 0.1, False),  # rad; ours 2 pi / 2^23
    "velocity_noise_std": (0.0, 100.0, False),  # rad/s; ours 1e-3
}
"""Allowed range of each scalar :class:`NonIdealities` field, as :data:`PARAM_RANGES`."""


@dataclass(frozen=True)
class NonIdealities:
    """Switchable non-idealities of the real hardware (docs/model.md, "Non-idealities").

    ``NonIdealities.ideal()`` turns all of them off; ``NonIdealities.realistic()`` is the default
    of the env. Magnitudes are our choices, documented with their reasoning in docs/model.md.
    """

    motor_saturation: bool = True
    """Limit the motor torque to the torque-speed envelope tau_max (1 - |omega_m|/omega_0)."""
    coulomb_friction: float = 0.005
    """F_c [Nm], motor-side Coulomb friction, 1 % of tau_max (0 disables)."""
    friction_smoothing_speed: float = 0.5
    """omega_s [rad/s] of the tanh regularisation of Coulomb friction."""
    deflection_noise_std: float = 2.0e-6
    """sigma [rad] of white noise on the measured deflection (encoder pair; 0 disables)."""
    deflection_resolution: float = 2.0 * math.pi / 2**23
    """q [rad], quantization step of the measured deflection: one count of a 23-bit load-side
    absolute encoder (0 disables)."""
    velocity_noise_std: float = 1.0e-3
    """sigma [rad/s] of white noise on measured motor and load velocities (0 disables)."""
    actuation_delay: bool = True
    """Apply each motor command one control period late."""
    param_randomization: float = 0.0
    """Per-episode +/- fraction for J_m, J_l, B_m and B_l (0 disables)."""
    stiffness_randomization: float | None = None
    """Per-episode +/- fraction for each level's K; None means the same as
    ``param_randomization``. The torque sensor infers torque with the nominal K, so a K error
    is invisible to every controller (docs/model.md, M10): the ``training`` preset keeps it 0."""

    def __post_init__(self) -> None:
        for name, (low, high, low_open) in NONIDEALITY_RANGES.items():
            _check_range(f"NonIdealities.{name}", getattr(self, name), low, high, low_open)
        for name in ("motor_saturation", "actuation_delay"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"NonIdealities.{name} must be True or False, got {value!r}")
        for name in ("param_randomization", "stiffness_randomization"):
            value = getattr(self, name)
            if value is not None and not (_is_number(value) and 0.0 <= value < 1.0):
                raise ValueError(f"NonIdealities.{name} must be in [0, 1), got {value!r}")

    @property
    def stiffness_fraction(self) -> float:
        """Effective +/- fraction for each level's K."""
        if self.stiffness_randomization is None:
            return self.param_randomization
        return self.stiffness_randomization

    @property
    def randomizes(self) -> bool:
        """True when any parameter is drawn per episode."""
        return self.param_randomization > 0.0 or self.stiffness_fraction > 0.0

    @classmethod
    def ideal(cls) -> NonIdealities:
        """Everything off: the nominal linear model with exact measurements."""
        return cls(
            motor_saturation=False,
            coulomb_friction=0.0,
            deflection_noise_std=0.0,
            deflection_resolution=0.0,
            velocity_noise_std=0.0,
            actuation_delay=False,
            param_randomization=0.0,
            stiffness_randomization=0.0,
        )

    @classmethod
    def realistic(
        cls, param_randomization: float = 0.0, stiffness_randomization: float | None = None
    ) -> NonIdealities:
        """All hardware effects on, with the documented magnitudes."""
        return cls(
            param_randomization=param_randomization,
            stiffness_randomization=stiffness_randomization,
        )

    @property
    def is_ideal(self) -> bool:
        """True when every effect is off."""
        return self == NonIdealities.ideal()


ENVELOPE_RANDOMIZATION = 0.4
"""+/- fraction of J_m, J_l, B_m, B_l in the envelope presets (docs/envelope.md); K nominal."""
ENVELOPE_NOISE_FACTOR = 3.0
"""``envelope-noisy``: the realistic sensor noise standard deviations times this."""

_REALISTIC = NonIdealities.realistic()
NONIDEALITY_PRESETS = {
    "ideal": NonIdealities.ideal(),
    "realistic": NonIdealities.realistic(),
    "training": NonIdealities.realistic(param_randomization=0.3, stiffness_randomization=0.0),
    "envelope": NonIdealities.realistic(
        param_randomization=ENVELOPE_RANDOMIZATION, stiffness_randomization=0.0
    ),
    "envelope-ideal": NonIdealities(
        deflection_noise_std=0.0,
        deflection_resolution=0.0,
        velocity_noise_std=0.0,
        actuation_delay=False,
        param_randomization=ENVELOPE_RANDOMIZATION,
        stiffness_randomization=0.0,
    ),
    "envelope-noisy": NonIdealities(
        deflection_noise_std=ENVELOPE_NOISE_FACTOR * _REALISTIC.deflection_noise_std,
        velocity_noise_std=ENVELOPE_NOISE_FACTOR * _REALISTIC.velocity_noise_std,
        param_randomization=ENVELOPE_RANDOMIZATION,
        stiffness_randomization=0.0,
    ),
    "envelope-no-delay": NonIdealities(
        actuation_delay=False,
        param_randomization=ENVELOPE_RANDOMIZATION,
        stiffness_randomization=0.0,
    ),
}
"""Named non-ideality sets accepted by the env's ``nonidealities=`` argument. ``training``:
realistic, with J_m, J_l, B_m, B_l drawn per episode within +/- 30 % (K stays nominal: its error
is invisible to the sensor, see ``stiffness_randomization``). ``envelope``: realistic with
J_m, J_l, B_m, B_l within +/- 40 %; ``envelope-ideal``: the same plant draws with exact sensors
and no actuation delay (friction and saturation stay); ``envelope-noisy``: 3 x the realistic
sensor noise; ``envelope-no-delay``: realistic sensors without the one-period delay. Training on
the envelope mixes the four sensor settings (agents/residual/vec_env.py,
:data:`ENVELOPE_SENSOR_PRESETS`; docs/envelope.md)."""
ENVELOPE_SENSOR_PRESETS = ("envelope-ideal", "envelope", "envelope-noisy", "envelope-no-delay")
"""The sensor settings of the envelope, each 1/4 of the training envs under ``envelope``."""


def nonidealities_preset(name: str) -> NonIdealities:
    """The named non-ideality preset; raises ValueError listing the choices."""
    try:
        return NONIDEALITY_PRESETS[name]
    except KeyError:
        raise ValueError(
            f"unknown nonidealities preset {name!r}; choose one of {sorted(NONIDEALITY_PRESETS)}"
        ) from None


RANDOMIZED_FIELDS = ("motor_inertia", "load_inertia", "motor_damping", "load_damping")
"""The fields that ``param_randomization`` draws per episode (with each level's K)."""


def check_randomization(params: DVSAParams, nonidealities: NonIdealities) -> None:
    """Refuse a randomization that can draw a plant outside :data:`PARAM_RANGES`: every field
    of :data:`RANDOMIZED_FIELDS` times (1 -/+ f), and each level's K times (1 -/+ f_K), must stay
    in range, so that no reset ever fails. ValueError names the field and the fraction."""
    f, f_K = nonidealities.param_randomization, nonidealities.stiffness_fraction
    for factor in (1.0 - f, 1.0 + f):
        for name in RANDOMIZED_FIELDS:
            value = getattr(params, name) * factor
            low, high, low_open = PARAM_RANGES[name]
            try:
                _check_range(f"DVSAParams.{name}", value, low, high, low_open)
            except ValueError as error:
                raise ValueError(
                    f"NonIdealities.param_randomization = {f:g} can draw {error}; narrow the "
                    f"randomization or move DVSAParams.{name} ({getattr(params, name)!r}) inside "
                    "its range"
                ) from None
    scale = params.level_stiffness_scale or (1.0,) * params.num_levels
    for factor in (1.0 - f_K, 1.0 + f_K):
        if f_K > 0 and any(not 0.01 <= s * factor <= 100.0 for s in scale):
            raise ValueError(
                f"NonIdealities.stiffness_randomization = {f_K:g} can draw a "
                "DVSAParams.level_stiffness_scale factor outside [0.01, 100]"
            )


def randomized(
    params: DVSAParams, fraction: float, rng, stiffness_fraction: float | None = None
) -> DVSAParams:
    """Draw a perturbed copy: J_m, J_l, B_m, B_l times U(1 - f, 1 + f) and each level's K times
    U(1 - f_K, 1 + f_K) (f_K = ``stiffness_fraction``, default f).

    ``rng`` is a ``numpy.random.Generator`` (the env's ``np_random``); no global state is used.
    One draw of 4 + L uniforms per call, whatever the fractions, so streams stay aligned.
    """
    f_K = fraction if stiffness_fraction is None else stiffness_fraction
    if fraction == 0.0 and f_K == 0.0:
        return params
    unit = rng.uniform(-1.0, 1.0, size=4 + params.num_levels)
    factors = 1.0 + unit * np.array([fraction] * 4 + [f_K] * params.num_levels)
    base_scale = params.level_stiffness_scale or (1.0,) * params.num_levels
    return params.replace(
        motor_inertia=params.motor_inertia * float(factors[0]),
        load_inertia=params.load_inertia * float(factors[1]),
        motor_damping=params.motor_damping * float(factors[2]),
        load_damping=params.load_damping * float(factors[3]),
        level_stiffness_scale=tuple(
            float(b * f) for b, f in zip(base_scale, factors[4:], strict=True)
        ),
    )


__all__ = [
    "DEG",
    "DVSAParams",
    "NONIDEALITY_RANGES",
    "NonIdealities",
    "PARAM_RANGES",
    "PRESETS",
    "NONIDEALITY_PRESETS",
    "ENVELOPE_SENSOR_PRESETS",
    "RANDOMIZED_FIELDS",
    "check_randomization",
    "preset",
    "nonidealities_preset",
    "randomized",
]
