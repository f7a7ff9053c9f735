"""Validated configuration of the adaptation supervisor (``adaptation_supervisor``)."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

from dr_plant_sim.config import AbsorberConfig, Frozen, PrimaryConfig
from pydantic import Field, field_validator, model_validator

Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class Strategy(StrEnum):
    """How the supervisor corrects the pair after the nominal DR is on."""

    RECURSIVE = 'recursive'  #: the generalized recursive correction, eqs. (18)-(28)
    SINGLE_STEP = 'single_step'  #: the Hosek-Olgac baseline (11), applied once
    OFF = 'off'  #: nominal DR only, no correction


class SteadyStateMeasure(StrEnum):
    """What the steady-state check (30) compares between the last two cycles of x_p."""

    WAVEFORM = 'waveform'  #: the paper's RMSE of the samples; noise adds ~2 sigma / A
    HARMONIC = 'harmonic'  #: the phasors at f^ only; noise adds ~sqrt(2 pi / L) sigma / A


class DivergenceTest(StrEnum):
    """How the safety routine tells a divergence from a transient."""

    #: The free response (x_p less the forced part at f^), block by block; see
    #: :mod:`dr_adaptation.free_response`.
    FREE_RESPONSE = 'free_response'
    #: The earlier rule: RMS(x_p) growing window after window by ``growth_factor``.
    RMS_TREND = 'rms_trend'


class TrackingMode(StrEnum):
    """Whether the pair follows the excitation frequency between corrections."""

    OFF = 'off'  #: the paper's scheme: f^ fixed (or detected once), k^, c^ at f^ only
    TRACK = 'track'  #: f^ and its rate estimated online, the pair retuned as f^ moves


class TrackingReference(StrEnum):
    """Which measured signal the excitation frequency is estimated from."""

    #: the excitation channel of the samples when it is finite (a force sensor or the
    #: shaker's drive signal), x_a otherwise (a rig that does not measure the force)
    AUTO = 'auto'
    EXCITATION = 'excitation'  #: the excitation channel only (not tracked when NaN)
    X_A = 'x_a'  #: x_a only (it carries the excitation while x_p is cancelled)


class Branch(StrEnum):
    """Which family of pairs (8) tunes the DR (:func:`dr_adaptation.tuning.pair_from_phasor`)."""

    POSITIVE = 'positive'  #: g > 0 with the smallest positive delay (the paper's)
    NEGATIVE = 'negative'  #: g < 0 with the delay half a period away
    #: the one whose rightmost root of (5) on the nominal model is further left
    AUTO = 'auto'


class NominalConfig(Frozen):
    """The nominal (hat) values the controller is tuned with (physics reference Sec. 3).

    ``frequency_hz = 0`` means: detect the excitation frequency from the measurements.
    The nominal primary is used only for the spectrum of (5), i.e. for T_c from (29).
    """

    #: m^_a [kg]: nominal absorber mass, in the tuning (8), the single step (11) and (5).
    absorber_mass: Positive = 0.52
    #: k^_a [N/m]: nominal coupling stiffness; in k^(0) = k^_a + k^_g (18) and the step (28).
    absorber_stiffness: NonNegative = 780.0
    #: c^_a [N s/m]: nominal coupling damping; in c^(0) = c^_a + c^_g (18) and the step (28).
    absorber_damping: NonNegative = 1.3
    #: k^_g [N/m]: nominal grounded stiffness of the absorber; in k^(0) and the single step (11).
    ground_stiffness: NonNegative = 45.0
    #: c^_g [N s/m]: nominal grounded damping of the absorber; in c^(0) and the single step (11).
    ground_damping: NonNegative = 0.25
    #: f^ [Hz]: nominal excitation frequency for (8), (22), (28) and the data windows;
    #: 0 = detect it from the measurements (see detection).
    frequency_hz: Annotated[float, Field(ge=0.0, le=1.0e5, allow_inf_nan=False)] = 7.53
    #: The nominal primary (mass, stiffness, damping, chain): only for the spectrum of (5),
    #: i.e. T_c (29) and the switch-on check (safety.model_check).
    primary: PrimaryConfig = PrimaryConfig()

    @property
    def absorber(self) -> AbsorberConfig:
        """The nominal absorber as an :class:`AbsorberConfig`."""
        return AbsorberConfig(
            mass=self.absorber_mass,
            stiffness=self.absorber_stiffness,
            damping=self.absorber_damping,
            ground_stiffness=self.ground_stiffness,
            ground_damping=self.ground_damping,
        )


class ScheduleConfig(Frozen):
    """When the nominal DR is switched on and when corrections start [s]."""

    #: t [s] at which the nominal DR (8) is switched on (before it g = 0: a passive absorber).
    dr_on_time: NonNegative = 5.0
    #: t [s] of the first correction attempt; then one every T_c (correction.interval).
    correction_start_time: NonNegative = 15.0

    @model_validator(mode='after')
    def _order(self) -> ScheduleConfig:
        if not self.correction_start_time >= self.dr_on_time:
            msg = (
                'correction_start_time must be at least dr_on_time = '
                f'{self.dr_on_time} s (got {self.correction_start_time})'
            )
            raise ValueError(msg)
        return self


class CorrectionConfig(Frozen):
    """The correction strategy, its data window and the gap between steps."""

    #: recursive: the correction (18)-(28); single_step: the Hosek-Olgac baseline (11), once;
    #: off: the nominal DR only.
    strategy: Strategy = Strategy.RECURSIVE
    #: N_c: whole nominal periods per data window (eq. 22).
    cycles_per_window: Annotated[int, Field(ge=1, le=1000)] = 3
    #: T_c [s], the time between correction attempts; 0 = from eq. (29) for the pair in force.
    interval: NonNegative = 5.0
    #: Stop after this many correction steps, undone ones included (0 = no limit).
    max_steps: Annotated[int, Field(ge=0)] = 0

    @field_validator('strategy', mode='before')
    @classmethod
    def _off_as_yaml_reads_it(cls, value: object) -> object:
        # YAML 1.1 (PyYAML, and rcl's parser) reads an unquoted `off` as false.
        return Strategy.OFF if value is False else value


class ThresholdsConfig(Frozen):
    """The checks (29)-(32) and the convergence test."""

    #: eps of T_s = ln(eps)/sigma (29): the fraction of a transient left.
    settle_fraction: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.02
    #: (30): RMSE between the last two cycles of x_p relative to their RMS, at most this.
    steady_state: Positive = 0.05
    #: (30) on the waveform (the paper) or on the component at f^ (noisy sensors).
    steady_state_measure: SteadyStateMeasure = SteadyStateMeasure.WAVEFORM
    #: (31): RMS(x_p) / RMS(x_a) at most this for the main terms to dominate.
    upper: Positive = 1.0
    #: (32): RMS(x_p) [m] at least this; below, noise dominates and corrections hold.
    lower: NonNegative = 0.0
    #: Converged when max(|dk|/k^, |dc|/c^) is below this (0 = never declared).
    converged_step: NonNegative = 0.0


class SafetyConfig(Frozen):
    """The supervisory routine that stops a diverging loop (sets ``enabled = false``)."""

    #: |x_p| or |x_a| above this [m] stops the DR (0 = no bound).
    max_displacement: NonNegative = 0.05
    #: free_response: the free part of x_p judged block by block (the default);
    #: rms_trend: RMS(x_p) growing window after window (the earlier rule).
    divergence_test: DivergenceTest = DivergenceTest.FREE_RESPONSE
    #: free_response: the free part growing by this fitted factor over a span of blocks
    #: is a divergence; rms_trend: the total growth over growth_windows windows.
    growth_factor: Annotated[float, Field(gt=1.0, allow_inf_nan=False)] = 3.0
    #: rms_trend: growth at every one of this many consecutive windows stops the DR.
    growth_windows: Annotated[int, Field(ge=2, le=1000)] = 4
    #: free_response: the shortest span [nominal periods] a growth rate is fitted over.
    growth_periods: Annotated[int, Field(ge=3, le=500)] = 10
    #: free_response: the free part is judged only above this fraction of the reference
    #: peak (the larger of the passive peak and the peak before the pair change).
    free_response_floor: Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)] = 0.05
    #: free_response: |x_p| growing so that it would pass this multiple of the reference
    #: peak by the next decision is a divergence.
    max_amplification: Annotated[float, Field(gt=1.0, allow_inf_nan=False)] = 2.5
    #: Do not switch the nominal DR on when the rightmost root of (5) on the nominal model
    #: (the hold's T/2 included) has a real part above -model_margin.
    model_check: bool = True
    #: [1/s] the decay rate the nominal model must predict for the nominal pair to be
    #: switched on (model_check); corrected pairs are not checked.
    model_margin: NonNegative = 0.0
    #: Undo a step when the steady RMS(x_p) after it is above this factor times the RMS
    #: it was computed from (a step must shrink the residual, (19)); 0 = never.
    revert_growth: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 1.2
    #: No correction step from a window in which the rig reported more than this
    #: fraction of the commands missed (the target held the last one); 1 = never refused.
    #: A fraction f held one sample each delays the force by f T on average, a phase
    #: error f w T: 2.4e-3 rad at 5 % and w T = 0.047 (7.5 Hz at 1 kHz), a sixth of the
    #: relative residual at which (32) holds on the emulated rig (3e-6 of 2.2e-4 m); a
    #: burst of n held samples weighs (n + 1) / 2 times more. Scale it with 1 / (w T).
    #: Reports spread their misses evenly over their range.
    max_missed_fraction: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = 0.05


class DetectionConfig(Frozen):
    """Frequency detection, used when ``nominal.frequency_hz`` is 0."""

    #: Length of the signal used for detection [s].
    window: Annotated[float, Field(gt=0.0, le=600.0, allow_inf_nan=False)] = 2.0


class TrackingConfig(Frozen):
    """Frequency tracking (:mod:`dr_adaptation.tracking`)."""

    #: off: the paper's scheme; track: f^ and its rate from x_a, the pair retuned (8) at
    #: the predicted f^ with the absorber model (T3) as f^ moves.
    mode: TrackingMode = TrackingMode.OFF
    #: auto: the samples' excitation channel when finite, else x_a; excitation; x_a.
    #: x_a also holds the free response of the loop, which biases the estimate when a
    #: lightly damped root of (5) lies near the excitation frequency.
    reference: TrackingReference = TrackingReference.AUTO
    #: Length of the newest x_a window the chirp (T1) is fitted over [s].
    window: Annotated[float, Field(gt=0.0, le=600.0, allow_inf_nan=False)] = 4.0
    #: An estimate whose fit leaves more than this fraction of the amplitude unexplained
    #: is not taken (a free response or a step in the window); f^ is carried on.
    max_residual: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.05
    #: Periods of f^ between two frequency estimates (and possible retunes).
    update_periods: Annotated[int, Field(ge=1, le=1000)] = 1
    #: Retune when the predicted f^ moved by more than this fraction of it since the
    #: pair in force was tuned (and by more than twice its standard error).
    retune_tolerance: Annotated[float, Field(gt=0.0, lt=0.1, allow_inf_nan=False)] = 2e-4
    #: Prior standard deviation of M = m_a / s in (T3), relative to m^_a.
    mass_uncertainty: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = 0.1
    #: Prior standard deviation of the actuator's extra delay d in (T3) [s].
    delay_uncertainty: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.002
    #: The DR is stopped when x_p's peak stays above this times the structure's own
    #: (the passive peak carried to f^ by the nominal model) for a correction interval.
    max_passive_ratio: Annotated[float, Field(gt=1.0, allow_inf_nan=False)] = 1.25
    #: One measured point of (T3) is kept per band of this relative width of f^.
    band: Annotated[float, Field(gt=0.0, le=0.5, allow_inf_nan=False)] = 0.002

    @field_validator('mode', mode='before')
    @classmethod
    def _off_as_yaml_reads_it(cls, value: object) -> object:
        # YAML 1.1 (PyYAML, and rcl's parser) reads an unquoted `off` as false.
        return TrackingMode.OFF if value is False else value


class TuningConfig(Frozen):
    """How the pair is computed from the absorber values (8)."""

    #: positive (the paper's), negative (g < 0, half a period of delay less or more) or
    #: auto (the better rightmost root of (5) on the nominal model at the switch-on).
    branch: Branch = Branch.POSITIVE


class SupervisorConfig(Frozen):
    """All ``adaptation_supervisor`` parameters of a scenario."""

    #: The nominal (hat) values the pair is tuned with (8); the nominal model of (5).
    nominal: NominalConfig = NominalConfig()
    #: When the nominal DR is switched on and when corrections start.
    schedule: ScheduleConfig = ScheduleConfig()
    #: The correction strategy, its data window N_c and the interval T_c.
    correction: CorrectionConfig = CorrectionConfig()
    #: The checks (29)-(32) and the convergence test.
    thresholds: ThresholdsConfig = ThresholdsConfig()
    #: The supervisory routine that stops a diverging loop (docs/supervisory-routine.md).
    safety: SafetyConfig = SafetyConfig()
    #: Detection of the excitation frequency f^, used when nominal.frequency_hz is 0.
    detection: DetectionConfig = DetectionConfig()
    #: Frequency tracking: off (the paper's scheme) or track.
    tracking: TrackingConfig = TrackingConfig()
    #: The family of pairs (8) used: positive, negative or auto.
    tuning: TuningConfig = TuningConfig()
    #: f_s [Hz] of the displacement samples (sample k at t_k = k / f_s); the same in every
    #: node of a scenario.
    sample_rate_hz: Annotated[float, Field(gt=0.0, le=1.0e6, allow_inf_nan=False)] = 1000.0
    #: Name of the controller node whose (gain, delay) the supervisor sets.
    controller_node: str = 'dr_controller'
    #: The controller must answer a parameter change within this time [s].
    service_timeout: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 5.0
