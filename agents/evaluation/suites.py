"""Evaluation cases and the named suites of ``evaluate.py``, as data.

An :class:`EvalCase` is one scenario run on one *plant* (the parameters the env simulates) with
one set of non-idealities, for a few seeds. The controller under test never sees the plant: it
is always built with the nominal :class:`DVSAParams` (the paper preset), so a plant that differs
from it is a model mismatch (docs/metrics.md, "Cases and suites").

The suites (sizes and run times in docs/metrics.md, "Suites"):

- ``paper``: ``step-0`` ... ``step-3`` and ``paper-application`` (Figs. 7, 8), ideal.
- ``paper-disturbance``: their ``-disturbance`` and ``-contact`` variants, ideal.
- ``mismatch``: J_m, J_l, B_m, B_l each x0.7 and x1.3, one at a time, on ``step-0`` ...
  ``step-3`` and ``paper-application``, ideal.
- ``robustness``: +/-30 % randomized parameters (``"training"``) on the same five scenarios,
  and the ``-disturbance`` and ``-contact`` variants, realistic.
- ``benchmark``: the final table, realistic (:func:`benchmark`).
- ``robustness-40``: J_m, J_l, B_m, B_l x0.6 and x1.4 and 64 +/-40 % draws per level on the
  step scenarios, realistic (:func:`robustness_40`).
- ``validation``: the benchmark's cases on other seeds, the suite ``train.py`` selects models
  on by default (:func:`validation`).
- ``validation-envelope``: the envelope's families on other scenarios and seeds than ``test``,
  for selection over the envelope (:func:`validation_envelope`).

Ideal cases are deterministic, so one seed says everything; with realistic non-idealities the
seed draws the sensor noise (and, under ``"training"``, the plant parameters).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

from dvsa_gym.params import DVSAParams, NonIdealities
from dvsa_gym.scenarios import NUM_PAPER_LEVELS, Scenario

NOMINAL = DVSAParams()
"""The controller's model, and the plant of every case without a mismatch (paper preset)."""

STEP_SCENARIOS = tuple(f"step-{level}" for level in range(NUM_PAPER_LEVELS))
"""Fig. 7: a 1 Nm step at each stiffness level."""
APPLICATION_SCENARIO = "paper-application"
"""Fig. 8: steps, a ramp and a stiffness switch over 10 s."""

MISMATCH_FIELDS = {
    "J_m": "motor_inertia",
    "J_l": "load_inertia",
    "B_m": "motor_damping",
    "B_l": "load_damping",
}
"""Paper symbol -> :class:`DVSAParams` field of the parameters the ``mismatch`` suite scales."""
MISMATCH_FACTORS = (0.7, 1.3)
"""Plant/nominal ratios of the ``mismatch`` suite: the +/-30 % of the paper's uncertainty set,
the same bound the DRC design assumes (agents/classical/drc.py, ``UncertaintySet.fraction``)."""

RANDOMIZED_SEEDS = tuple(range(8))
"""Seeds of the +/-30 % randomized-parameter cases: 8 plant draws per scenario."""
NOISY_SEEDS = tuple(range(4))
"""Seeds of the realistic (noisy) cases with the nominal plant: 4 noise realizations."""

TEST_FAMILIES = (
    "step",
    "step-reversal",
    "ramp",
    "sine",
    "chirp",
    "switch-loaded",
    "contact-disturbance",
    "mismatch-40",
    "randomized-40",
    "sensors",
)
"""The families of the sealed ``test`` suite, one per family of the envelope (docs/envelope.md)."""
FAMILIES = tuple(
    dict.fromkeys(
        ("step", "application", "disturbance", "contact", "mismatch", "randomized", "custom")
        + TEST_FAMILIES
    )
)
"""Values of :attr:`EvalCase.family`, the rows of the per-family table."""


@dataclass(frozen=True)
class EvalCase:
    """One scenario on one plant with one set of non-idealities, for ``seeds``.

    Attributes:
        name: unique within a run (the scenario name, plus the mismatch for mismatch cases).
        scenario: a registered scenario name, a JSON path or a :class:`Scenario`.
        family: what the case tests (one of :data:`FAMILIES`), the row of the summary table.
        plant: the parameters the env simulates (the controller keeps :data:`NOMINAL`).
        plant_label: short description of ``plant`` for tables (``"nominal"``, ``"J_m x1.3"``).
        nonidealities: ``"ideal"``, ``"realistic"``, ``"training"`` or a :class:`NonIdealities`.
        seeds: one episode per seed; episode i of a case resets its env row with ``seeds[i]``.
    """

    name: str
    scenario: str | Scenario
    family: str
    plant: DVSAParams = field(default=NOMINAL)
    plant_label: str = "nominal"
    nonidealities: str | NonIdealities = "realistic"
    seeds: tuple[int, ...] = (0,)

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(
                f"EvalCase.family must be one of {list(FAMILIES)}, got {self.family!r}"
            )
        seeds = tuple(int(s) for s in self.seeds)
        if not seeds:
            raise ValueError(f"EvalCase {self.name!r} needs at least one seed")
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"EvalCase {self.name!r} has repeated seeds {list(seeds)}")
        object.__setattr__(self, "seeds", seeds)

    @property
    def scenario_name(self) -> str:
        """The scenario's name (for a JSON path: the ``name`` field inside the file)."""
        return self.scenario.name if isinstance(self.scenario, Scenario) else str(self.scenario)

    @property
    def nonidealities_label(self) -> str:
        """The preset's name, or ``"custom"`` for a :class:`NonIdealities` object."""
        return self.nonidealities if isinstance(self.nonidealities, str) else "custom"

    def replace(self, **changes: object) -> EvalCase:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def family_of(scenario_name: str) -> str:
    """The family of a registered scenario's name; ``"custom"`` for anything else."""
    if scenario_name.endswith("-disturbance"):
        return "disturbance"
    if scenario_name.endswith("-contact"):
        return "contact"
    if scenario_name in STEP_SCENARIOS:
        return "step"
    if scenario_name == APPLICATION_SCENARIO:
        return "application"
    return "custom"


def _case(scenario: str, nonidealities: str, seeds: Sequence[int], family: str | None = None):
    return EvalCase(
        name=scenario,
        scenario=scenario,
        family=family or family_of(scenario),
        nonidealities=nonidealities,
        seeds=tuple(seeds),
    )


def _variants(suffix: str) -> tuple[str, ...]:
    return tuple(f"{name}-{suffix}" for name in (*STEP_SCENARIOS, APPLICATION_SCENARIO))


def paper() -> tuple[EvalCase, ...]:
    """Figs. 7 and 8 as in the paper: nominal plant, ideal sensors and actuator."""
    return tuple(_case(s, "ideal", (0,)) for s in (*STEP_SCENARIOS, APPLICATION_SCENARIO))


def paper_disturbance() -> tuple[EvalCase, ...]:
    """The ``-disturbance`` and ``-contact`` variants of Figs. 7 and 8, ideal otherwise."""
    names = _variants("disturbance") + _variants("contact")
    return tuple(_case(s, "ideal", (0,)) for s in names)


def mismatch() -> tuple[EvalCase, ...]:
    """One plant parameter off by a fixed factor at a time, at every level and in Fig. 8.

    8 plants (J_m, J_l, B_m, B_l times 0.7 and 1.3) x 5 scenarios, ideal sensors, one seed.
    """
    cases = []
    for symbol, field_name in MISMATCH_FIELDS.items():
        for factor in MISMATCH_FACTORS:
            plant = NOMINAL.replace(**{field_name: getattr(NOMINAL, field_name) * factor})
            label = f"{symbol} x{factor:g}"
            for scenario in (*STEP_SCENARIOS, APPLICATION_SCENARIO):
                cases.append(
                    EvalCase(
                        name=f"{scenario} [{label}]",
                        scenario=scenario,
                        family="mismatch",
                        plant=plant,
                        plant_label=label,
                        nonidealities="ideal",
                        seeds=(0,),
                    )
                )
    return tuple(cases)


def _randomized(scenarios: Sequence[str], seeds: Sequence[int]) -> tuple[EvalCase, ...]:
    return tuple(
        EvalCase(
            name=f"{s} [random +/-30 %]",
            scenario=s,
            family="randomized",
            plant_label="random +/-30 %",
            nonidealities="training",
            seeds=tuple(seeds),
        )
        for s in scenarios
    )


def robustness() -> tuple[EvalCase, ...]:
    """Realistic non-idealities: +/-30 % randomized parameters (``"training"``) at every level
    and in Fig. 8, and the disturbance and contact variants with sensor noise."""
    cases = list(_randomized((*STEP_SCENARIOS, APPLICATION_SCENARIO), RANDOMIZED_SEEDS))
    cases += [_case(s, "realistic", NOISY_SEEDS) for s in _variants("disturbance")]
    cases += [_case(s, "realistic", NOISY_SEEDS) for s in _variants("contact")]
    return tuple(cases)


WIDE_MISMATCH_FACTORS = (0.6, 1.4)
"""Plant/nominal ratios of the ``robustness-40`` suite (issue 13's floors for ``arc``)."""
WIDE_RANDOMIZED_SEEDS = tuple(range(64))
"""Plant draws per level of the ``robustness-40`` suite."""


def robustness_40() -> tuple[EvalCase, ...]:
    """Realistic sensors and friction on ``step-0`` ... ``step-3``: J_m, J_l, B_m, B_l each
    x0.6 and x1.4, one at a time (one seed), and 64 draws of all four within +/- 40 % per level
    (K nominal). Wider than the +/- 30 % the DRC design assumes."""
    cases = []
    for symbol, field_name in MISMATCH_FIELDS.items():
        for factor in WIDE_MISMATCH_FACTORS:
            plant = NOMINAL.replace(**{field_name: getattr(NOMINAL, field_name) * factor})
            label = f"{symbol} x{factor:g}"
            for scenario in STEP_SCENARIOS:
                cases.append(
                    EvalCase(
                        name=f"{scenario} [{label}]",
                        scenario=scenario,
                        family="mismatch",
                        plant=plant,
                        plant_label=label,
                        nonidealities="realistic",
                        seeds=(0,),
                    )
                )
    wide = NonIdealities.realistic(param_randomization=0.4, stiffness_randomization=0.0)
    cases += [
        EvalCase(
            name=f"{s} [random +/-40 %]",
            scenario=s,
            family="randomized",
            plant_label="random +/-40 %",
            nonidealities=wide,
            seeds=WIDE_RANDOMIZED_SEEDS,
        )
        for s in STEP_SCENARIOS
    ]
    return tuple(cases)


def _benchmark_families(
    noisy_seeds: Sequence[int], randomized_seeds: Sequence[int]
) -> tuple[EvalCase, ...]:
    cases = [_case(s, "realistic", noisy_seeds) for s in (*STEP_SCENARIOS, APPLICATION_SCENARIO)]
    cases += [_case(f"{s}-disturbance", "realistic", noisy_seeds) for s in STEP_SCENARIOS]
    cases += [_case(f"{s}-contact", "realistic", noisy_seeds) for s in STEP_SCENARIOS]
    cases += _randomized(STEP_SCENARIOS, randomized_seeds)
    return tuple(cases)


def benchmark() -> tuple[EvalCase, ...]:
    """The final table (docs/results.md), every case with realistic non-idealities.

    Every step level, Fig. 8, the disturbance and contact variants of every step level, and
    +/-30 % randomized parameters at every level; 4 noise seeds per nominal case and 8 plant
    draws per randomized case. Fig. 8's 10 s variants (disturbance, contact, randomized) are
    left to the ``robustness`` suite: each costs as much as ten step cases (100k control
    periods at 10 kHz), and the step variants already test the same rejection at every level.
    """
    return _benchmark_families(NOISY_SEEDS, RANDOMIZED_SEEDS)


VALIDATION_NOISY_SEEDS = tuple(range(100, 116))
"""Noise seeds of the validation suite's nominal-plant cases (the benchmark uses 0-3)."""
VALIDATION_RANDOMIZED_SEEDS = tuple(range(100, 132))
"""Plant draws of the validation suite's randomized cases (the benchmark uses 0-7)."""


def validation() -> tuple[EvalCase, ...]:
    """The benchmark's cases on other seeds, four times as many: 16 noise seeds per nominal
    case, 32 plant draws per randomized case (the benchmark's mix of families, so a mean over
    its episodes weighs the families as the benchmark does). The randomized cases need the
    many draws: the stiff-plant limit cycle of docs/residual.md appears in a minority of them.

    ``train.py`` selects the model it keeps on this suite (docs/residual.md, "Model
    selection"), so the benchmark's own seeds never inform training.
    """
    return _benchmark_families(VALIDATION_NOISY_SEEDS, VALIDATION_RANDOMIZED_SEEDS)


def _reference_cases(
    table: Sequence[tuple[str, Scenario]], noisy_seeds: Sequence[int], ideal_seeds: Sequence[int]
) -> list[EvalCase]:
    """One realistic case per (family, scenario) of ``table`` on ``noisy_seeds`` and, for
    :data:`TEST_IDEAL_FAMILIES`, an ideal one on ``ideal_seeds`` (the nominal plant)."""
    cases: list[EvalCase] = []
    for family, scenario in table:
        cases.append(
            EvalCase(
                name=scenario.name,
                scenario=scenario,
                family=family,
                nonidealities="realistic",
                seeds=tuple(noisy_seeds),
            )
        )
        if family in TEST_IDEAL_FAMILIES:
            cases.append(
                EvalCase(
                    name=f"{scenario.name} [ideal]",
                    scenario=scenario,
                    family=family,
                    nonidealities="ideal",
                    seeds=tuple(ideal_seeds),
                )
            )
    return cases


def _mismatch_40_cases(
    by_name: Mapping[str, Scenario], prefix: str, seeds: Sequence[int]
) -> list[EvalCase]:
    """The ``mismatch-40`` family: J_m, J_l, B_m, B_l each x0.6 and x1.4, one at a time (the
    controller keeps :data:`NOMINAL`), on ``<prefix>-step-1`` and ``<prefix>-step-2``
    (alternating) and on ``<prefix>-sine-2``, realistic sensors, ``seeds`` the noise seeds."""
    cases = []
    for i, (symbol, field_name) in enumerate(MISMATCH_FIELDS.items()):
        for j, factor in enumerate(WIDE_MISMATCH_FACTORS):
            plant = NOMINAL.replace(**{field_name: getattr(NOMINAL, field_name) * factor})
            label = f"{symbol} x{factor:g}"
            step_name = (f"{prefix}-step-1", f"{prefix}-step-2")[(i + j) % 2]
            for name in (step_name, f"{prefix}-sine-2"):
                cases.append(
                    EvalCase(
                        name=f"{name} [{label}]",
                        scenario=by_name[name],
                        family="mismatch-40",
                        plant=plant,
                        plant_label=label,
                        nonidealities="realistic",
                        seeds=tuple(seeds),
                    )
                )
    return cases


def _randomized_40_cases(
    by_name: Mapping[str, Scenario], prefix: str, ideal_level: int, seeds: Sequence[int]
) -> list[EvalCase]:
    """The ``randomized-40`` family: J and B drawn within +/- 40 % (``envelope``) on the step
    scenarios ``<prefix>-step-<level>`` of every level, and with ideal sensors
    (``envelope-ideal``) on the one of ``ideal_level``, one plant draw per seed."""
    levels = [(level, "envelope", "") for level in range(NUM_PAPER_LEVELS)]
    return [
        EvalCase(
            name=f"{prefix}-step-{level} [random +/-40 %{suffix}]",
            scenario=by_name[f"{prefix}-step-{level}"],
            family="randomized-40",
            plant_label="random +/-40 %",
            nonidealities=preset,
            seeds=tuple(seeds),
        )
        for level, preset, suffix in [*levels, (ideal_level, "envelope-ideal", ", ideal sensors")]
    ]


def _sensor_cases(scenarios: Sequence[Scenario], seeds: Sequence[int]) -> list[EvalCase]:
    """The ``sensors`` family: 3 x the noise (``envelope-noisy``) and no actuation delay
    (``envelope-no-delay``) on each of ``scenarios``, J and B drawn within +/- 40 %."""
    return [
        EvalCase(
            name=f"{scenario.name} [{preset}]",
            scenario=scenario,
            family="sensors",
            plant_label="random +/-40 %",
            nonidealities=preset,
            seeds=tuple(seeds),
        )
        for preset in ("envelope-noisy", "envelope-no-delay")
        for scenario in scenarios
    ]


VALIDATION_ENVELOPE_NOISY_SEEDS = (1000, 1001)
"""Noise seeds of the ``validation-envelope`` suite's realistic cases (1000-1999: no other
suite uses them)."""
VALIDATION_ENVELOPE_IDEAL_SEEDS = (1000,)
"""Ideal cases are deterministic: one episode says everything."""
VALIDATION_ENVELOPE_RANDOMIZED_SEEDS = tuple(range(1100, 1106))
"""Plant draws of the ``validation-envelope`` suite's +/-40 % randomized cases."""


def validation_envelope() -> tuple[EvalCase, ...]:
    """Model selection over the operating envelope (``train.py --validation-suite
    validation-envelope``; docs/envelope.md, "The suites"): the families of ``test`` on other
    scenarios (:mod:`agents.evaluation.envelope_validation`) and other seeds, built as
    :func:`test` builds its cases:

    - the reference families, ``switch-loaded`` and ``contact-disturbance`` on the nominal plant
      with realistic sensors (2 noise seeds) and, for :data:`TEST_IDEAL_FAMILIES`, ideal ones;
    - ``mismatch-40``: J_m, J_l, B_m, B_l each x0.6 and x1.4, one at a time, on ``val-step-1``,
      ``val-step-2`` (alternating) and ``val-sine-2``, realistic (as ``test`` builds it);
    - ``randomized-40``: J and B drawn within +/- 40 % (``envelope``) on the four step
      scenarios, 6 draws each, and with ideal sensors (``envelope-ideal``) on ``val-step-0``;
    - ``sensors``: ``envelope-noisy`` and ``envelope-no-delay`` on ``val-step-1`` and
      ``val-sine-2``, 2 draws each.
    """
    from agents.evaluation.envelope_validation import scenarios

    table = scenarios()
    by_name = {scenario.name: scenario for _, scenario in table}
    cases = _reference_cases(
        table, VALIDATION_ENVELOPE_NOISY_SEEDS, VALIDATION_ENVELOPE_IDEAL_SEEDS
    )
    cases += _mismatch_40_cases(by_name, "val", VALIDATION_ENVELOPE_IDEAL_SEEDS)
    cases += _randomized_40_cases(by_name, "val", 0, VALIDATION_ENVELOPE_RANDOMIZED_SEEDS)
    sensed = [by_name["val-step-1"], by_name["val-sine-2"]]
    cases += _sensor_cases(sensed, VALIDATION_ENVELOPE_NOISY_SEEDS)
    return tuple(cases)


SMOKE_SEEDS = (900,)
"""Seed of the ``smoke`` suite (no other suite uses it)."""


def smoke() -> tuple[EvalCase, ...]:
    """Two 1 s cases (``step-0`` and ``step-0-disturbance``, realistic, one seed): a suite for
    tests of the tools that score on a suite (``benchmarks/seeds.py``), not for results."""
    return tuple(_case(s, "realistic", SMOKE_SEEDS) for s in ("step-0", "step-0-disturbance"))


TEST_NOISY_SEEDS = (7000, 7001)
"""Noise seeds of the ``test`` suite's realistic cases (no other suite uses 7000-7999)."""
TEST_IDEAL_SEEDS = (7000,)
"""Ideal cases are deterministic: one episode says everything."""
TEST_RANDOMIZED_SEEDS = tuple(range(7100, 7108))
"""Plant draws of the ``test`` suite's +/-40 % randomized cases."""
TEST_IDEAL_FAMILIES = ("step", "sine", "chirp", "switch-loaded", "contact-disturbance")
"""Families whose scenarios also run with ideal sensors (the others: realistic only)."""


def test() -> tuple[EvalCase, ...]:
    """The sealed test suite (docs/envelope.md, "The suites"): every family of the envelope,
    used for nothing during training or selection.

    - the reference families (``step``, ``step-reversal``, ``ramp``, ``sine`` up to 50 Hz,
      ``chirp`` up to 100 Hz), ``switch-loaded`` and ``contact-disturbance``: the scenarios of
      :mod:`agents.evaluation.sealed` on the nominal plant with realistic sensors (2 noise
      seeds) and, for :data:`TEST_IDEAL_FAMILIES`, also with ideal sensors;
    - ``mismatch-40``: J_m, J_l, B_m, B_l each x0.6 and x1.4, one at a time, on
      ``test-step-1``, ``test-step-2`` (alternating) and ``test-sine-2``, realistic;
    - ``randomized-40``: J and B drawn within +/- 40 % (``envelope``) on the four step
      scenarios, 8 draws each, and with ideal sensors (``envelope-ideal``) on ``test-step-3``;
    - ``sensors``: 3 x the sensor noise (``envelope-noisy``) and no actuation delay
      (``envelope-no-delay``) on ``test-step-2`` and ``test-sine-2``, 2 draws each.
    """
    from agents.evaluation.sealed import scenarios

    table = scenarios()
    by_name = {scenario.name: scenario for _, scenario in table}
    cases = _reference_cases(table, TEST_NOISY_SEEDS, TEST_IDEAL_SEEDS)
    cases += _mismatch_40_cases(by_name, "test", TEST_IDEAL_SEEDS)
    cases += _randomized_40_cases(by_name, "test", 3, TEST_RANDOMIZED_SEEDS)
    cases += _sensor_cases([by_name["test-step-2"], by_name["test-sine-2"]], TEST_NOISY_SEEDS)
    return tuple(cases)


test.__test__ = False  # not a pytest test, whatever imports it


SUITES: Mapping[str, Callable[[], tuple[EvalCase, ...]]] = {
    "paper": paper,
    "paper-disturbance": paper_disturbance,
    "mismatch": mismatch,
    "robustness": robustness,
    "benchmark": benchmark,
    "validation": validation,
    "validation-envelope": validation_envelope,
    "robustness-40": robustness_40,
    "smoke": smoke,
    "test": test,
}
"""Suite name -> the function that builds its cases."""


def suite_names() -> list[str]:
    return list(SUITES)


def suite(name: str) -> tuple[EvalCase, ...]:
    """The cases of the named suite; raises ValueError listing the choices."""
    try:
        return SUITES[name]()
    except KeyError:
        raise ValueError(f"unknown suite {name!r}; choose one of {suite_names()}") from None


__all__ = [
    "APPLICATION_SCENARIO",
    "EvalCase",
    "FAMILIES",
    "MISMATCH_FACTORS",
    "MISMATCH_FIELDS",
    "NOMINAL",
    "STEP_SCENARIOS",
    "SUITES",
    "benchmark",
    "family_of",
    "suite",
    "suite_names",
    "validation",
    "validation_envelope",
]
