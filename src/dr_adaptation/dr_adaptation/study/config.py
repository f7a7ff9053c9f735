"""The study file of ``dr-study``: a base scenario and the distributions of a case family.

A study file is YAML::

    base_scenario: paper_sim.yaml       # relative to the study file
    cases: 1000                         # default case count (--cases)
    seed: 0                             # default seed (--seed)
    chunk_size: 250                     # cases per batch run
    plant:                              # the real plant, one distribution per field
      primary_mass: {uniform: [1.0, 3.0]}
      ...
    inaccuracy:                         # nominal = real x factor (extra_delay: seconds)
      absorber_stiffness: {relative: 0.08}
      ...
    schedule: {...}                     # the schedule rule (StudySchedule)
    criteria: {...}                     # labels and counts (StudyCriteria)
    convergence_map: [inaccuracy.absorber_stiffness, inaccuracy.gain_scale]
    sensor_noise_std: 0.0
    overrides: []                       # node.dotted.name=value, applied to every case

A distribution is one of ``{uniform: [lo, hi]}`` (absolute range), ``{relative: x}``
(the factor 1 + u, u uniform in [-x, x]), ``{choice: [a, b, ...]}`` (equally likely) or
``{value: v}`` (a bare number is a value). Every field states the range its values must
lie in; a distribution reaching outside it is an error naming the field.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, NamedTuple

from dr_common.parameters import (
    ParameterError,
    describe_validation_error,
    read_parameter_file,
    read_yaml_file,
)
from dr_plant_sim.config import Frozen
from pydantic import Field, ValidationError, ValidationInfo, field_validator, model_validator

from ..scenario import ScenarioError, apply_overrides, scenario_from_document

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class StudyError(ValueError):
    """A study file is unreadable or one of its values is out of range."""


class Bound(NamedTuple):
    """The range a field's values must lie in, and its unit."""

    low: float
    high: float
    low_open: bool
    unit: str

    def contains(self, low: float, high: float) -> bool:
        """Return True if [low, high] lies inside the range."""
        above = low > self.low if self.low_open else low >= self.low
        return above and high <= self.high

    def describe(self) -> str:
        left = '(' if self.low_open else '['
        right = ']' if math.isfinite(self.high) else ')'
        return f'{left}{self.low:g}, {self.high:g}{right} [{self.unit}]'


def _bound(low: float, high: float = math.inf, low_open: bool = False,
           unit: str = '1') -> Bound:
    return Bound(low, high, low_open, unit)


class Distribution(Frozen):
    """One of ``uniform: [lo, hi]``, ``relative: x``, ``choice: [...]``, ``value: v``."""

    uniform: tuple[Finite, Finite] | None = None
    relative: Annotated[float, Field(ge=0.0, lt=1.0)] | None = None
    choice: tuple[Finite, ...] | None = None
    value: Finite | None = None

    @model_validator(mode='before')
    @classmethod
    def _bare_number(cls, data: Any) -> Any:
        if isinstance(data, (int, float)) and not isinstance(data, bool):
            return {'value': data}
        return data

    @model_validator(mode='after')
    def _exactly_one(self) -> Distribution:
        given = [name for name in ('uniform', 'relative', 'choice', 'value')
                 if getattr(self, name) is not None]
        if len(given) != 1:
            msg = ('give exactly one of uniform: [lo, hi], relative: x, choice: [...], '
                   f'value: v (got {given or "none"})')
            raise ValueError(msg)
        if self.uniform is not None and not self.uniform[0] <= self.uniform[1]:
            msg = f'uniform: [lo, hi] needs lo <= hi (got {list(self.uniform)})'
            raise ValueError(msg)
        if self.choice is not None and not self.choice:
            msg = 'choice needs at least one value'
            raise ValueError(msg)
        return self

    def support(self) -> tuple[float, float]:
        """Return the smallest and the largest value it can give."""
        if self.uniform is not None:
            return self.uniform
        if self.relative is not None:
            return 1.0 - self.relative, 1.0 + self.relative
        if self.choice is not None:
            return min(self.choice), max(self.choice)
        assert self.value is not None
        return self.value, self.value

    def sample(self, u: float) -> float:
        """Return the value for the uniform variate u in [0, 1)."""
        if self.uniform is not None:
            low, high = self.uniform
            return low + (high - low) * u
        if self.relative is not None:
            return 1.0 + self.relative * (2.0 * u - 1.0)
        if self.choice is not None:
            return self.choice[min(int(u * len(self.choice)), len(self.choice) - 1)]
        assert self.value is not None
        return self.value

    def describe(self) -> str:
        name = next(n for n in ('uniform', 'relative', 'choice', 'value')
                    if getattr(self, n) is not None)
        value = getattr(self, name)
        return f'{name} {list(value) if isinstance(value, tuple) else value}'


class _Family(Frozen):
    """Fields that are distributions, each checked against its :class:`Bound`."""

    BOUNDS: ClassVar[dict[str, Bound]] = {}

    @field_validator('*', mode='after')
    @classmethod
    def _in_range(cls, value: Distribution, info: ValidationInfo) -> Distribution:
        bound = cls.BOUNDS[str(info.field_name)]
        low, high = value.support()
        if not bound.contains(low, high):
            msg = f'must lie in {bound.describe()} (the distribution gives {low:g} .. {high:g})'
            raise ValueError(msg)
        return value


class PlantFamily(_Family):
    """The real plant of a case (the physical values of ``plant_sim``)."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        'primary_mass': _bound(0.0, low_open=True, unit='kg'),
        'primary_frequency_hz': _bound(0.0, 1.0e4, low_open=True, unit='Hz'),
        'primary_damping': _bound(0.0, unit='N s/m'),
        'mass_ratio': _bound(0.0, 10.0, low_open=True),
        'absorber_tuning': _bound(0.0, 10.0, low_open=True),
        'absorber_damping': _bound(0.0, unit='N s/m'),
        'ground_stiffness_ratio': _bound(0.0, 10.0),
        'ground_damping': _bound(0.0, unit='N s/m'),
        'excitation_amplitude': _bound(0.0, 1.0e6, low_open=True, unit='N'),
        'excitation_ratio': _bound(0.0, 10.0, low_open=True),
        'sample_rate_hz': _bound(0.0, 1.0e6, low_open=True, unit='Hz'),
    }

    primary_mass: Distribution  #: m_p [kg]
    primary_frequency_hz: Distribution  #: f_p = sqrt(k_p / m_p) / (2 pi) [Hz]
    primary_damping: Distribution  #: c_p [N s/m]
    mass_ratio: Distribution  #: m_a / m_p
    absorber_tuning: Distribution  #: sqrt(k_a / m_a) / (2 pi f), f the excitation's
    absorber_damping: Distribution  #: c_a [N s/m]
    ground_stiffness_ratio: Distribution  #: k_g / k_a
    ground_damping: Distribution  #: c_g [N s/m]
    excitation_amplitude: Distribution  #: [N]
    excitation_ratio: Distribution  #: f / f_p
    sample_rate_hz: Distribution  #: f_s [Hz] (usually a choice)


def _one() -> Distribution:
    return Distribution(value=1.0)


class InaccuracyFamily(_Family):
    """The errors of a case: nominal = real x factor; the actuator's gain and delay."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        'absorber_mass': _bound(0.0, low_open=True),
        'absorber_stiffness': _bound(0.0),
        'absorber_damping': _bound(0.0),
        'ground_stiffness': _bound(0.0),
        'ground_damping': _bound(0.0),
        'frequency': _bound(0.0, low_open=True),
        'gain_scale': _bound(0.0, low_open=True),
        'extra_delay': _bound(0.0, 1.0, unit='s'),
    }

    absorber_mass: Distribution = Field(default_factory=_one)  #: m^_a / m_a
    absorber_stiffness: Distribution = Field(default_factory=_one)  #: k^_a / k_a
    absorber_damping: Distribution = Field(default_factory=_one)  #: c^_a / c_a
    ground_stiffness: Distribution = Field(default_factory=_one)  #: k^_g / k_g
    ground_damping: Distribution = Field(default_factory=_one)  #: c^_g / c_g
    frequency: Distribution = Field(default_factory=_one)  #: f^ / f
    gain_scale: Distribution = Field(default_factory=_one)  #: the actuator's g~ / g
    #: The actuator's extra delay [s] (absolute).
    extra_delay: Distribution = Field(default_factory=lambda: Distribution(value=0.0))


class StudySchedule(Frozen):
    """The schedule rule of every case (times in s).

    DR on at ``dr_on_time``; first correction at dr_on_time + T_c + ``settle_margin``;
    then a correction every T_c (``correction.interval``), at most ``steps`` steps
    (``correction.max_steps``); the run ends ``slack_intervals`` T_c plus
    ``final_windows`` data windows (N_c / f^ each) after the correction event that
    checks the last step, padded up to a multiple of ``duration_bin``. The slack is
    room for the waits of the steady-state check (30), which put every later step off
    by the time it waited. T_c is (29) for the realised nominal pair on the real
    plant, T_s + N_c / f^ with T_s = ln(eps) / sigma, capped at ``max_interval``. When
    that pair is unstable (T_c infinite) the ``fallback`` is used: ``desired_pair``,
    T_c of the desired pair on the real plant (if it is unstable too: ``max_interval``),
    or ``max_interval`` itself.
    """

    dr_on_time: Positive = 5.0
    settle_margin: NonNegative = 3.0
    steps: Annotated[int, Field(ge=1, le=100)] = 5
    final_windows: Annotated[int, Field(ge=1, le=100)] = 2
    slack_intervals: Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)] = 0.0
    max_interval: Annotated[float, Field(gt=0.0, le=600.0, allow_inf_nan=False)] = 15.0
    duration_bin: Annotated[float, Field(gt=0.0, le=600.0, allow_inf_nan=False)] = 10.0
    #: The passive peak is max |x_p| over this many seconds before the switch-on.
    passive_window: Positive = 1.0
    fallback: Literal['desired_pair', 'max_interval'] = 'desired_pair'

    @model_validator(mode='after')
    def _passive_fits(self) -> StudySchedule:
        if not self.passive_window <= self.dr_on_time:
            msg = (f'passive_window must be at most dr_on_time = {self.dr_on_time} s '
                   f'(got {self.passive_window})')
            raise ValueError(msg)
        return self


class StudyCriteria(Frozen):
    """How cases are labelled and counted."""

    #: sigma [1/s] below which a pair counts as stable (the label ``stable``).
    stable_abscissa: Annotated[float, Field(lt=0.0, allow_inf_nan=False)] = -0.3
    #: Converged: final RMS(x_p) at most this fraction of the nominal DR's (1 %).
    converged_ratio: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.01
    #: A stop of an unstable case is late if its peak ratio is above this.
    late_stop_peak_ratio: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 3.0
    #: Rightmost roots computed per spectrum (the abscissa needs the first only).
    spectrum_roots: Annotated[int, Field(ge=1, le=64)] = 2


#: The names of the drawn inputs, ``plant.<field>`` and ``inaccuracy.<field>``, in order.
INPUT_NAMES: tuple[str, ...] = (
    *(f'plant.{name}' for name in PlantFamily.model_fields),
    *(f'inaccuracy.{name}' for name in InaccuracyFamily.model_fields),
)


class StudyConfig(Frozen):
    """All fields of a study file."""

    base_scenario: str
    cases: Annotated[int, Field(ge=1, le=10_000_000)] = 1000
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    chunk_size: Annotated[int, Field(ge=1, le=100_000)] = 250
    plant: PlantFamily
    inaccuracy: InaccuracyFamily = InaccuracyFamily()
    schedule: StudySchedule = StudySchedule()
    criteria: StudyCriteria = StudyCriteria()
    #: The two inputs on the axes of the convergence map.
    convergence_map: tuple[str, str] = ('inaccuracy.absorber_stiffness',
                                        'inaccuracy.gain_scale')
    #: plant_sim.sensor.noise_std of every case [m].
    sensor_noise_std: NonNegative = 0.0
    #: ``node.dotted.name=value`` items applied to every case, last (they win).
    overrides: tuple[str, ...] = ()

    @field_validator('convergence_map')
    @classmethod
    def _known_inputs(cls, value: tuple[str, str]) -> tuple[str, str]:
        unknown = [name for name in value if name not in INPUT_NAMES]
        if unknown:
            msg = f'unknown input(s) {unknown}; allowed: {", ".join(INPUT_NAMES)}'
            raise ValueError(msg)
        return value


class Study(NamedTuple):
    """A validated study file and the base scenario it names."""

    config: StudyConfig
    base_document: dict[str, Any]  #: the base scenario's parameter file, as parsed
    path: str  #: the study file
    base_path: str  #: the base scenario file


def validate_study(document: Any, source: str = '<study>') -> StudyConfig:
    """Validate a parsed study file; :class:`StudyError` naming the fields."""
    if not isinstance(document, dict):
        msg = f'{source}: a study file must be a mapping of fields'
        raise StudyError(msg)
    try:
        return StudyConfig.model_validate(document)
    except ValidationError as err:
        raise StudyError(f'{source}: {describe_validation_error(err)}') from None


def load_study(path: str | Path, cases: int | None = None, seed: int | None = None) -> Study:
    """Read and validate a study file and its base scenario (with the overrides).

    ``cases`` and ``seed`` replace the file's defaults (validated the same way).
    """
    path = Path(path)
    try:
        document = read_yaml_file(path, 'study file')
    except ParameterError as err:
        raise StudyError(str(err)) from None
    if isinstance(document, dict):
        document = dict(document)
        if cases is not None:
            document['cases'] = cases
        if seed is not None:
            document['seed'] = seed
    config = validate_study(document, str(path))
    base_path = path.parent / config.base_scenario
    try:
        base = read_parameter_file(base_path)
    except ParameterError as err:
        raise StudyError(f'{path}: base_scenario: {err}') from None
    try:
        scenario_from_document(base, str(base_path))
    except ScenarioError as err:
        raise StudyError(f'{path}: base_scenario: {err}') from None
    try:
        scenario_from_document(apply_overrides(base, config.overrides), 'the base scenario')
    except ScenarioError as err:
        raise StudyError(f'{path}: overrides: {err}') from None
    return Study(config, base, str(path), str(base_path))
