"""The supervisor state machine of the adaptive DR (the flow chart, paper Fig. 2).

One object that the ROS node, the offline runner and the replay tool all drive. It is
event-driven: it names the next sample it wants to look at (``next_event_sample``);
the driver calls :meth:`Supervisor.on_event` with the most recent samples up to and
including that one, and applies the returned pair from the *next* sample on. Between
events nothing needs to be computed, so a driver may run thousands of samples in a
tight loop.

Events are: monitoring (every data window: the safety routine and the status), the
switch-on of the nominal DR (``schedule.dr_on_time``) and the correction attempts
(from ``schedule.correction_start_time``, then every T_c (29)). A correction attempt
runs the checks (30)-(32), measures G^ (22) and applies the recursive step (28), (18),
(20) or the single-step baseline (11).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from enum import IntEnum, StrEnum
from typing import NamedTuple

import numpy as np
from dr_plant_sim.config import AbsorberConfig, PrimaryConfig
from dr_plant_sim.plant import PRIMARY_DOF, second_order_model
from numpy.typing import ArrayLike

from .config import (
    Branch,
    DivergenceTest,
    NominalConfig,
    SteadyStateMeasure,
    Strategy,
    SupervisorConfig,
    TrackingMode,
    TrackingReference,
)
from .correction import (
    cycle_mismatch,
    harmonic_cycle_mismatch,
    measured_transfer,
    recursive_step,
    rms,
    single_step,
)
from .free_response import FreeResponseAssessment, FreeResponseMonitor, free_part
from .frequency import FrequencyError
from .tracking import ChirpEstimate, PhasorModel, PhasorPoint, estimate_chirp
from .tuning import pair_from_phasor, tuned_pair


class State(IntEnum):
    """Supervisor states; the values are those of ``dr_interfaces/AdaptationStatus``."""

    PASSIVE = 0  #: before the DR is switched on (g = 0)
    WAITING_STEADY_STATE = 1  #: waiting for T_c or for the steady-state check (30)
    CORRECTING = 2  #: a correction step was applied at this event
    HOLDING = 3  #: holding the pair: validity check (31) failed, or no steps left
    HOLDING_NOISE_FLOOR = 4  #: RMS(x_p) below the lower threshold (32)
    INOPERABLE = 5  #: the step was not a number (no excitation, G^ = 0 or inf)
    CONVERGED = 6  #: the step became negligible; holding and monitoring
    SAFETY_STOP = 7  #: divergence detected, DR disabled
    OFF = 8  #: strategy ``off``: the nominal DR without corrections
    REVERTED = 9  #: the last step left a larger steady residual; its pair was undone
    MANUAL = 10  #: a pair set by hand on the controller; adaptation paused until resumed


class EventKind(StrEnum):
    """Why the supervisor looked at the data."""

    MONITOR = 'monitor'
    DR_ON = 'dr_on'
    CORRECTION = 'correction'


class Decision(NamedTuple):
    """What the supervisor decided at one event (one ``AdaptationStatus``)."""

    sample: int  #: the last sample the decision used; a new pair applies from sample + 1
    time: float  #: sample / f_s [s]
    kind: EventKind
    state: State
    reason: str
    step: int  #: correction steps applied so far
    gain: float  #: g in force after the decision [N/m]
    delay: float  #: tau in force after the decision [s]
    enabled: bool  #: False after a safety stop
    pair_changed: bool  #: the driver must apply (gain, delay, enabled) from sample + 1
    k_hat: float  #: k^ in force [N/m]
    c_hat: float  #: c^ in force [N s/m]
    dk: float  #: this event's dk [N/m] (NaN if no step was computed)
    dc: float  #: this event's dc [N s/m] (NaN if no step was computed)
    g_measured: complex  #: G^ (22), NaN if not measured
    rms_x_p: float  #: RMS of x_p over the window [m]
    rms_x_a: float  #: RMS of x_a over the window [m]
    frequency_hz: float  #: f^ in use (nominal, detected or tracked), NaN before detection
    next_event_sample: int  #: -1 when no further event is wanted
    #: standard error of f^ [Hz] (tracking; NaN when f^ is not estimated online)
    frequency_std_hz: float = math.nan
    #: estimated df/dt [Hz/s] (tracking; NaN when f^ is not estimated online)
    frequency_rate_hz_per_s: float = math.nan


NAN_COMPLEX = complex(math.nan, math.nan)


class UndoPoint(NamedTuple):
    """What a step replaced, kept until the next steady window judges the step."""

    k_hat: float  #: k^ before the step [N/m]
    c_hat: float  #: c^ before the step [N s/m]
    gain: float  #: g before the step [N/m]
    delay: float  #: tau before the step [s]
    rms_x_p: float  #: the steady RMS(x_p) the step was computed from [m]


class Snapshot(NamedTuple):
    """What :meth:`Supervisor.refuse` restores: the state before an event."""

    gain: float  #: g [N/m]
    delay: float  #: tau [s]
    enabled: bool
    k_hat: float  #: [N/m]
    c_hat: float  #: [N s/m]
    step: int  #: correction steps in force
    taken: int  #: steps taken, undone ones included (what max_steps counts)
    steps_done: bool  #: no step after the one in force
    reverts_in_a_row: int


@functools.lru_cache(maxsize=4096)
def passive_response(nominal: NominalConfig, frequency_hz: float) -> float:
    """|X_p / F| of the nominal plant (1) with the DR off (u = 0) at f [m/N]."""
    model = second_order_model(nominal.primary, nominal.absorber)
    s = 2j * math.pi * frequency_hz
    dynamic = model.stiffness + s * model.damping + s * s * model.mass
    response = np.linalg.solve(dynamic, model.excitation_input.astype(complex))
    return float(abs(response[PRIMARY_DOF]))


@functools.lru_cache(maxsize=256)
def nominal_model_abscissa(primary: PrimaryConfig, absorber: AbsorberConfig, gain: float,
                           delay: float) -> float | None:
    """Rightmost real part of (5) for (gain, delay) on a plant [1/s]; None if unknown.

    Cached: the supervisors of a batch that share their nominal values ask once.
    """
    from .spectrum import SpectrumError, coupled_spectrum

    try:
        return float(coupled_spectrum(primary, absorber, gain, delay,
                                      count=1).spectral_abscissa)
    except SpectrumError:
        return None


def decision_modules(config: SupervisorConfig) -> tuple[str, ...]:
    """Return the modules the decisions of a supervisor with ``config`` import on first use.

    scipy is imported only where it is used (a process that needs none of it starts
    quicker): the spectrum of (5) (numpy only), which the switch-on and the model check
    use, always; scipy.optimize when f^ is detected (``nominal.frequency_hz`` 0) or
    tracked (``tracking.mode``). What must not pay the import inside a decision
    imports these first (the supervisor node before its run, dr-simulate before its
    clock starts).
    """
    names = ['dr_adaptation.spectrum']
    if config.nominal.frequency_hz == 0 or config.tracking.mode is TrackingMode.TRACK:
        names.append('scipy.optimize')
    return tuple(names)


def import_decision_modules(config: SupervisorConfig) -> tuple[str, ...]:
    """Import :func:`decision_modules` of ``config`` now; return their names."""
    import importlib

    names = decision_modules(config)
    for name in names:
        importlib.import_module(name)
    return names


#: After this many steps undone in a row the supervisor takes no more steps (holds).
MAX_REVERTS_IN_A_ROW = 2
#: Tracking on the excitation: the newest quarter of the window and the whole window
#: disagreeing by more than this many standard errors is a change of the excitation.
CHANGE_SIGMAS = 5.0
#: Tracking: the chirp fit (T1) takes every k-th sample of x_a, about this many a period.
SAMPLES_PER_PERIOD = 16
#: Tracking: the uncertainty of a point of (T3) from a recursive step, as a fraction of
#: the step |dk + j w dc|. A step is a fixed-point iteration on (T2) whose remaining
#: error is |1 - rho| / |rho| of the step for a coupling known to rho (k^_a + j w c^_a
#: over the real one); 0.3 stands for a coupling known to about 25 %.
STEP_UNCERTAINTY = 0.3
#: Tracking: the smallest uncertainty of a point of (T3), relative to |Z_i| (the
#: resolution of one window's G^ (22)).
POINT_RESOLUTION = 1e-4
#: Reports of missed commands kept (note_missed_commands); the gate needs those that
#: overlap one window, and the oldest are dropped as the windows move on.
MISSED_REPORTS_KEPT = 1024
_new_decision = tuple.__new__


class Supervisor:
    """The adaptation supervisor: schedule, checks, correction steps, safety routine.

    Parameters
    ----------
    config : SupervisorConfig
        Nominal values, schedule, strategy, thresholds, safety and detection settings.
    """

    def __init__(self, config: SupervisorConfig) -> None:
        self.config = config
        self.sample_rate_hz = config.sample_rate_hz
        nominal = config.nominal
        self.k_hat = nominal.absorber.total_stiffness  # k^(0) = k^_a + k^_g
        self.c_hat = nominal.absorber.total_damping  # c^(0) = c^_a + c^_g
        self.frequency_hz = nominal.frequency_hz if nominal.frequency_hz > 0 else math.nan
        self.gain = 0.0
        self.delay = 0.0
        self.enabled = True
        self.state = State.PASSIVE
        self.step = 0
        fs = self.sample_rate_hz
        self._dr_on_sample: int | None = max(0, round(config.schedule.dr_on_time * fs) - 1)
        self._correction_sample: int | None = None
        self._correction_start = max(
            self._dr_on_sample + 1, round(config.schedule.correction_start_time * fs) - 1)
        self._last_event = -1
        #: RMS(x_p) of the last growth_windows monitoring windows (safety routine).
        self._growth: deque[float] = deque(maxlen=config.safety.growth_windows)
        #: (k_hat, c_hat, gain, delay, RMS(x_p) it was computed from) before the last step,
        #: until the next steady window shows whether the step shrank the residual.
        self._undo: UndoPoint | None = None
        self._reverted: UndoPoint | None = None
        self._taken = 0  #: steps taken, undone ones included (what max_steps counts)
        self._steps_done = False  #: no step after the one in force (its check pending)
        self._reverts_in_a_row = 0
        #: (gain, delay, enabled, k_hat, c_hat, step, and the step counters) before the event.
        self._before: Snapshot | None = None
        #: The sample of the last resume after a manual override (refuse() undoes it).
        self._resumed_at: int | None = None
        self._detection_samples = max(8, round(config.detection.window * fs))
        self._window_for = math.nan
        self._window = 0
        #: The free response since the last pair change (divergence_test free_response).
        self._free: FreeResponseMonitor | None = None
        self._free_assessment: FreeResponseAssessment | None = None
        #: Warnings about the configuration found while running (the node logs them).
        self.warnings: list[str] = []
        self._model_pair: tuple[float, float, float | None] | None = None
        #: The reason of a safety stop the driver could not apply (asked again).
        self._stop_pending: str | None = None
        #: Peak |x_p| of the passive structure seen before the switch-on [m].
        self._passive_peak = 0.0
        #: First correction event that waited for a growing free response (this pair).
        self._growing_since: int | None = None
        #: (first sample, last sample, commands missed) as the rig reported them, oldest
        #: first (note_missed_commands); empty offline, where nothing is missed.
        self._missed_reports: deque[tuple[int, int, int]] = deque(maxlen=MISSED_REPORTS_KEPT)
        tracking = config.tracking
        #: Tracking: f^ and its rate from x_a at every event, the pair retuned (T1)-(T3).
        self._tracking = tracking.mode is TrackingMode.TRACK
        self.frequency_std_hz = math.nan
        self.frequency_rate_hz_per_s = math.nan
        self._tracking_samples = max(8, round(tracking.window * fs))
        #: The absorber model (T3) the pair is tuned from while tracking.
        self._model: PhasorModel | None = None
        if self._tracking:
            self._model = PhasorModel.nominal(
                self.k_hat, nominal.absorber_mass, self.c_hat,
                mass_std=tracking.mass_uncertainty * nominal.absorber_mass,
                delay_std=tracking.delay_uncertainty, band=tracking.band)
        #: The models before the last step (undo) and of the step undone last.
        self._undo_model: PhasorModel | None = None
        self._reverted_model: PhasorModel | None = None
        #: The frequency the pair in force was tuned at [Hz] (tracking).
        self._tuned_at_hz = math.nan
        #: The frequency the step in force was measured at [Hz] (tracking).
        self._step_hz = math.nan
        #: (sample, f^ [Hz]) of the last estimate taken (tracking).
        self._tracked_at: tuple[int, float] | None = None
        #: First sample after a change of the excitation seen by the tracker.
        self._changed_at: int | None = None
        #: Tracking: (sample, peak of x_p / the amplification bound) of the events of the
        #: last correction interval T_c, oldest first.
        self._amplification: deque[tuple[int, float]] = deque()
        #: f^ at the switch-on, where the passive peak was measured [Hz].
        self._switched_on_hz = math.nan
        #: The model and _tuned_at_hz before the event (refuse() restores them).
        self._before_tracking: tuple[PhasorModel | None, float] = (None, math.nan)
        #: The negative-gain family of (8) (tuning.branch; auto decides at the switch-on).
        self._negative = config.tuning.branch is Branch.NEGATIVE
        self._history_length = self._needed_history()
        if self._tracking:
            self._history_length = max(self._history_length, self._tracking_samples)
        self.next_event_sample = min(self._dr_on_sample, self._monitor_spacing() - 1)

    # ----------------------------------------------------------------- sizes
    def _period_samples(self) -> float:
        """One nominal period f_s / f^ in samples (NaN before detection)."""
        return self.sample_rate_hz / self.frequency_hz

    def _window_samples(self) -> int:
        """N_c nominal periods in samples: the data window of (22)."""
        if self._window_for != self.frequency_hz:  # computed once per f^ (a hot path)
            self._window_for = self.frequency_hz
            self._window = max(1, round(self.config.correction.cycles_per_window
                                        * self._period_samples()))
        return self._window

    def _monitor_spacing(self) -> int:
        if math.isnan(self.frequency_hz):
            return self._detection_samples
        if self._tracking:
            return max(1, round(self.config.tracking.update_periods * self._period_samples()))
        return self._window_samples()

    @property
    def history_length(self) -> int:
        """How many of the most recent samples :meth:`on_event` may need."""
        return self._history_length

    def _needed_history(self) -> int:
        needed = self._detection_samples
        if not math.isnan(self.frequency_hz):
            # A window, and the blocks of the free response that end in it (up to two
            # periods before it, see FreeResponseMonitor.history_needed).
            needed = max(needed, self._window_samples() + 2 * math.ceil(self._period_samples())
                         + 2)
        return needed

    # ----------------------------------------------------------------- events
    def on_event(self, sample: int, x_p: ArrayLike, x_a: ArrayLike,
                 excitation: ArrayLike | None = None) -> Decision:
        """Decide at ``sample`` from the most recent samples of x_p and x_a [m].

        Parameters
        ----------
        sample : int
            Must equal :attr:`next_event_sample`.
        x_p, x_a : array_like
            The newest ``min(history_length, sample + 1)`` measured samples, the last one
            being ``sample``.
        excitation : array_like, optional
            The same samples of the excitation channel [N] (NaN where not measured);
            only frequency tracking reads it (``tracking.reference``).

        Returns
        -------
        Decision
            If ``pair_changed``, the driver applies ``(gain, delay, enabled)`` from
            ``sample + 1``.
        """
        if sample != self.next_event_sample:
            msg = f'event at sample {sample}, but the next event is {self.next_event_sample}'
            raise ValueError(msg)
        xp = np.asarray(x_p, dtype=float)
        xa = np.asarray(x_a, dtype=float)
        expected = min(self.history_length, sample + 1)
        if xp.shape != (expected,) or xa.shape != (expected,):
            msg = (f'on_event needs the newest {expected} samples of x_p and x_a '
                   f'(got {xp.shape} and {xa.shape})')
            raise ValueError(msg)
        force = None
        if excitation is not None:
            force = np.asarray(excitation, dtype=float)
            if force.shape != (expected,):
                msg = (f'on_event needs the newest {expected} samples of the excitation '
                       f'(got {force.shape})')
                raise ValueError(msg)
        since_last = min(expected, sample - self._last_event)
        self._last_event = sample
        if self._stop_pending is not None:  # a refused safety stop: ask again
            why, self._stop_pending = self._stop_pending, None
            self._before = self._snapshot(enabled=True)
            return self._finish(sample, EventKind.MONITOR, State.SAFETY_STOP,
                                f'{why} (asked again)', rms_p=math.nan, rms_a=math.nan,
                                changed=True, final=True)
        self._before = self._snapshot()
        self._before_tracking = (self._model, self._tuned_at_hz)
        # One pass over the new samples: the peak is NaN or inf if any sample is.
        peak_p = float(np.abs(xp[-since_last:]).max())
        peak = max(peak_p, float(np.abs(xa[-since_last:]).max()))
        if self.gain == 0 and math.isfinite(peak_p):  # the passive structure
            self._passive_peak = max(self._passive_peak, peak_p)
        if not math.isfinite(peak):
            return self._finish(sample, EventKind.MONITOR, self.state,
                                'non-finite sample in the data; holding the pair',
                                rms_p=math.nan, rms_a=math.nan)
        bound = self.config.safety.max_displacement
        if bound > 0 and peak > bound:
            return self._safety_stop(
                sample, f'displacement {peak:.3g} m above the bound {bound:.3g} m')
        tracking_note = self._track(sample, xa, force) if self._tracking else None
        self._free_assessment = None
        if self._free is not None and self.gain != 0 and self.enabled:
            self._free.update(sample, xp)
            # The amplitude bound looks one data window ahead (the paper's monitoring
            # cadence) even when tracking looks at the data every period.
            horizon = max(self._monitor_spacing(), self._window_samples())
            assessment = self._free.assess(horizon / self.sample_rate_hz)
            self._free_assessment = assessment
            if assessment.diverging:
                return self._diverging(sample, assessment.reason, xp, xa)
        if self._tracking and self.gain != 0 and self.enabled:
            amplifying = self._amplifying(sample, peak_p)
            if amplifying is not None:
                return self._diverging(sample, amplifying, xp, xa)
        if sample == self._dr_on_sample:
            return self._switch_on(sample, xp, xa)
        if sample == self._correction_sample:
            decision = self._correct(sample, xp, xa)
        else:
            decision = self._monitor(sample, xp, xa)
        if self._tracking and tracking_note is None:
            return self._retuned(decision)
        return decision

    # ----------------------------------------------------------------- tracking
    def _track(self, sample: int, xa: np.ndarray, force: np.ndarray | None) -> str | None:
        """Estimate f^ and its rate from the newest x_a or excitation (T1).

        Returns why not, if not. ``tracking.reference`` chooses the signal: the
        excitation channel is the excitation alone; x_a carries it too while x_p is
        cancelled, with the loop's free response beside it.

        An estimate whose fit leaves more than ``tracking.max_residual`` of the amplitude
        unexplained is not taken: the window holds more than one chirp (a free response
        after a pair change, or a step of the excitation inside the window). f^ is then
        held, its rate taken as 0, until a window is explained again: a rate fitted
        across a change is not one to extrapolate (seen carrying f^ 35 mHz off within
        3 s after a step). On the excitation channel a change is also looked for in the
        newest quarter of the window (see below); on x_a it is not, since the free
        response of a nearby root fits one chirp over a short window as well as a step.
        """
        if xa.size < self._tracking_samples:
            return 'frequency not tracked yet: the first window is not full'
        reference = self.config.tracking.reference
        signal = xa
        if reference is not TrackingReference.X_A:
            if force is not None and bool(np.all(np.isfinite(force[-self._tracking_samples:]))):
                signal = force
            elif reference is TrackingReference.EXCITATION:
                return 'frequency not tracked: no finite excitation samples in the window'
        length = self._tracking_samples
        short = max(8, length // 4)
        if self._changed_at is not None:  # the window starts at the change
            if sample - self._changed_at >= length:
                self._changed_at = None
            else:
                length = max(short, sample - self._changed_at)
        guess = self.frequency_hz if self._tracked_at is not None else None
        try:
            estimate = self._chirp(signal[-length:], guess)
        except FrequencyError as err:
            return f'frequency not tracked: {err}'
        limit = self.config.tracking.max_residual
        explained = estimate.residual <= limit
        if signal is not xa and self._tracked_at is not None and length > short:
            # The excitation alone: if the newest quarter disagrees with the whole
            # window (beyond CHANGE_SIGMAS standard errors, or the window is not one
            # chirp), the excitation changed within the window (a step, or the corner
            # of a ramp): take the estimate from the quarter and grow the window from
            # the change. (Not done on x_a: its free response fits one chirp over a
            # short window as well.)
            try:
                newest = self._chirp(signal[-short:], guess)
            except FrequencyError:
                newest = None
            if newest is not None and newest.residual <= limit:
                spread = math.hypot(newest.std_error_hz, estimate.std_error_hz)
                if (not explained or abs(newest.frequency_hz - estimate.frequency_hz)
                        > CHANGE_SIGMAS * spread):
                    estimate, explained = newest, True
                    self._changed_at = sample + 1 - short
        if not explained and self._tracked_at is not None:
            self.frequency_rate_hz_per_s = 0.0
            return (f'frequency held: the chirp fit leaves {estimate.residual:.3g} of the '
                    f'amplitude (> {limit:g})')
        self._tracked_at = (sample, estimate.frequency_hz)
        self.frequency_hz = estimate.frequency_hz
        self.frequency_std_hz = estimate.std_error_hz
        self.frequency_rate_hz_per_s = estimate.rate_hz_per_s
        if self._free is not None:
            self._free.set_frequency(self.frequency_hz)
        return None

    def _chirp(self, signal: np.ndarray, guess: float | None) -> ChirpEstimate:
        """Fit (T1) to ``signal``, about SAMPLES_PER_PERIOD samples a period of it.

        The newest sample is always one of those taken; the statistical error grows by
        sqrt(stride) only. Raises FrequencyError, also for an estimate outside
        (0, f_s / 2).
        """
        stride = 1
        if guess is not None:
            stride = max(1, int(self.sample_rate_hz / (SAMPLES_PER_PERIOD * guess)))
        rate = self.frequency_rate_hz_per_s if guess is not None else 0.0
        estimate = estimate_chirp(signal[::-1][::stride][::-1], self.sample_rate_hz / stride,
                                  guess, rate)
        if not 0.0 < estimate.frequency_hz < 0.5 * self.sample_rate_hz:
            msg = f'estimate {estimate.frequency_hz:.6g} Hz outside (0, f_s / 2)'
            raise FrequencyError(msg)
        return estimate

    def _amplifying(self, sample: int, peak_p: float) -> str | None:
        """Why the tracked DR amplifies the structure's response, or None.

        While f^ moves, the pair is tuned from the model (T3) away from the frequencies
        it was measured at; a poor model leaves a pair that is stable but mistuned, whose
        forced response can exceed what the structure alone would do. The structure
        alone is the passive peak measured before the switch-on, carried to the current
        f^ by the nominal model's passive response |X_p(f^)| / |X_p(f_on)|. Peaks of
        x_p above ``tracking.max_passive_ratio`` times that on average over a whole
        correction interval T_c are no transient (by (29) those have decayed to
        settle_fraction in T_c): the DR makes things worse than no DR. The average, not
        every peak: a residual that beats dips below the bound and comes back.
        """
        if not (self._passive_peak > 0 and math.isfinite(self._switched_on_hz)):
            return None
        alone = self._passive_peak * (passive_response(self.config.nominal, self.frequency_hz)
                                      / passive_response(self.config.nominal,
                                                         self._switched_on_hz))
        bound = self.config.tracking.max_passive_ratio * alone
        history, interval = self._amplification, self._interval_samples()
        if history and sample - history[-1][0] > interval:
            history.clear()  # no events for T_c (the DR was off): start again
        history.append((sample, peak_p / bound))
        while len(history) > 1 and sample - history[1][0] >= interval:
            history.popleft()  # the oldest kept is the last one at least T_c back
        lasted = sample - history[0][0]
        mean = sum(ratio for _, ratio in history) / len(history)
        # The mean over T_c, not every peak: a beat of the residual takes the peaks below
        # the bound and back within T_c, and it is the level that is worse than no DR.
        if lasted < interval or not mean > 1.0:
            return None
        return (f'the peaks of |x_p| averaged {mean:.3g}x the bound '
                f'({self.config.tracking.max_passive_ratio:g}x the {alone:.3g} m the structure '
                f'alone would reach at {self.frequency_hz:.5g} Hz) over '
                f'{lasted / self.sample_rate_hz:.3g} s, a whole correction interval: the '
                'tracked DR amplifies the response')

    def _frequency_moves(self) -> bool:
        """Tracking, and f^ moves by more than the retune tolerance over two periods.

        Otherwise the forced response repeats from cycle to cycle (no retune within
        the span (30) compares) and the paper's check applies as it is; the block fit of
        the free part is blind to a transient close to f^ (a beat), which (30) sees.
        """
        if not self._tracking or not math.isfinite(self.frequency_rate_hz_per_s):
            return False
        span = 2.0 / self.frequency_hz
        return (abs(self.frequency_rate_hz_per_s) * span
                > self.config.tracking.retune_tolerance * self.frequency_hz)

    def _predicted_frequency(self) -> float:
        """f^ extrapolated to the middle of the time until the next event [Hz]."""
        rate = self.frequency_rate_hz_per_s
        if not (self._tracking and math.isfinite(rate)):
            return self.frequency_hz
        ahead = 0.5 * self._monitor_spacing() / self.sample_rate_hz
        return self.frequency_hz + rate * ahead

    def _retuned(self, decision: Decision) -> Decision:
        """``decision`` with the pair retuned (8) at the predicted f^ if f^ moved.

        Only a DR that is on and the supervisor's own (not paused, not stopped), and
        only when the decision did not set a pair itself (a step or an undo is tuned
        at the predicted f^ already).
        """
        if (decision.pair_changed or self.gain == 0 or not self.enabled
                or decision.state in (State.MANUAL, State.SAFETY_STOP)):
            return decision
        target = self._predicted_frequency()
        moved = abs(target - self._tuned_at_hz)
        tolerance = max(self.config.tracking.retune_tolerance * target,
                        2.0 * self.frequency_std_hz)
        if not moved > tolerance:
            return decision
        try:
            gain, delay = self._tuned()
        except ValueError:
            return decision
        self.gain, self.delay = gain, delay
        return decision._replace(
            gain=gain, delay=delay, pair_changed=True,
            reason=f'{decision.reason}; retuned at f^ = {target:.6g} Hz '
            f'(moved {moved * 1e3:.3g} mHz)')

    def _windows(self, xp: np.ndarray, xa: np.ndarray) -> tuple[float, float]:
        n = min(xp.size, self._window_samples())
        return rms(xp[-n:]), rms(xa[-n:])

    def _monitor(self, sample: int, xp: np.ndarray, xa: np.ndarray) -> Decision:
        if math.isnan(self.frequency_hz):
            rms_p, rms_a = rms(xp), rms(xa)
        else:
            rms_p, rms_a = self._windows(xp, xa)
        reason = 'monitoring'
        safety = self.config.safety
        if (safety.divergence_test is DivergenceTest.RMS_TREND and self.gain != 0
                and self.enabled):
            self._growth.append(rms_p)
            recent = list(self._growth)
            growing = len(recent) == safety.growth_windows and all(
                b > a for a, b in zip(recent, recent[1:], strict=False))
            if (growing and recent[0] > 0 and recent[-1] / recent[0] >= safety.growth_factor
                    and rms_p > self.config.thresholds.lower):
                return self._safety_stop(
                    sample, f'RMS(x_p) grew {recent[-1] / recent[0]:.3g}x over '
                    f'{safety.growth_windows} consecutive windows')
        return self._finish(sample, EventKind.MONITOR, self.state, reason, rms_p=rms_p,
                            rms_a=rms_a)

    def _switch_on(self, sample: int, xp: np.ndarray, xa: np.ndarray) -> Decision:
        self._dr_on_sample = None
        if math.isnan(self.frequency_hz):
            detected = self._detect(xp)
            if detected is not None:
                self._dr_on_sample = sample + self._monitor_spacing()
                return self._finish(sample, EventKind.DR_ON, State.INOPERABLE,
                                    f'cannot switch the DR on: {detected}',
                                    rms_p=rms(xp), rms_a=rms(xa))
        if self.config.tuning.branch is Branch.AUTO:
            self._negative = self._better_branch_is_negative()
        gain, delay = self._tuned()
        predicted = self._predicted_decay(gain, delay)
        if predicted is not None:
            return self._safety_stop(sample, f'the nominal DR is not switched on: {predicted}')
        self.gain, self.delay = gain, delay
        self._switched_on_hz = self.frequency_hz
        self._growth.clear()
        self._warn_interval()
        if self.config.safety.divergence_test is DivergenceTest.FREE_RESPONSE:
            self._free = self._new_free_response()
            self._free.start_segment(sample + 1)
        strategy = self.config.correction.strategy
        if strategy is Strategy.OFF:
            state, reason = State.OFF, 'nominal DR on (strategy off: no corrections)'
        else:
            state, reason = State.WAITING_STEADY_STATE, 'nominal DR on'
            self._correction_sample = max(self._correction_start, sample + 1)
        if self.warnings:
            reason += f'; warning: {self.warnings[-1]}'
        rms_p, rms_a = self._windows(xp, xa)
        return self._finish(sample, EventKind.DR_ON, state, reason, rms_p=rms_p,
                            rms_a=rms_a, changed=True)

    def _better_branch_is_negative(self) -> bool:
        """tuning.branch auto: whether g < 0 has the rightmost root of (5) further left.

        Both families tune s = j w onto (7); the rest of the spectrum differs. Judged on
        the nominal model for the pairs as applied (the hold's T/2 included); a pair
        whose spectrum cannot be had counts as unstable. Ties keep the paper's g > 0.
        """
        abscissae = []
        for negative in (False, True):
            gain, delay = self._tuned(negative)
            sigma = self._nominal_model_abscissa(gain, delay)
            abscissae.append(math.inf if sigma is None else sigma)
        return abscissae[1] < abscissae[0]

    def _detect(self, signal: np.ndarray) -> str | None:
        """Detect f^ from ``signal``; return an error text instead of raising."""
        from .frequency import detect_frequency

        data = signal[-self._detection_samples:]
        try:
            estimate = detect_frequency(data, self.sample_rate_hz)
        except ValueError as err:
            return f'frequency detection failed: {err}'
        if not estimate.frequency_hz > 0:
            return f'frequency detection gave {estimate.frequency_hz} Hz'
        self.frequency_hz = float(estimate.frequency_hz)
        if self._needed_history() > self._history_length:
            self.frequency_hz = math.nan
            msg = (f'detection.window {self.config.detection.window} s is shorter than '
                   f'{self.config.correction.cycles_per_window} cycles at '
                   f'{estimate.frequency_hz:.4g} Hz')
            return msg
        return None

    def _tuned(self, negative: bool | None = None) -> tuple[float, float]:
        """(g_n, tau_n) from (8) with m^_a, k^, c^ and f^ (eq. 20).

        ``negative``: the family of (8) to use (default: the one chosen, tuning.branch).

        Tracking: from the model (T3) at the predicted f^, on the branch nearest the
        delay in force (a wrap of the phase does not make tau jump by a period), with
        the delay lengthened for the chirp: x_a(t - tau) lags by w tau - pi r tau^2, not
        w tau, while f^ rises at r [Hz/s].
        """
        mass = self.config.nominal.absorber_mass
        negative = self._negative if negative is None else negative
        if self._tracking and self._model is not None:
            frequency = self._predicted_frequency()
            omega = 2.0 * math.pi * frequency
            near = self.delay if self.gain != 0 else None
            pair = pair_from_phasor(self._model.phasor(frequency), frequency,
                                    negative=negative, near_delay=near)
            rate = self.frequency_rate_hz_per_s if math.isfinite(
                self.frequency_rate_hz_per_s) else 0.0
            delay = pair.delay + math.pi * rate * pair.delay**2 / omega
            self._tuned_at_hz = frequency
            return float(pair.gain), float(delay)
        if negative:
            omega = 2.0 * math.pi * self.frequency_hz
            phasor = complex(self.k_hat - mass * omega * omega, omega * self.c_hat)  # (12)
            pair = pair_from_phasor(phasor, self.frequency_hz, negative=True)
            return float(pair.gain), float(pair.delay)
        pair = tuned_pair(mass, self.k_hat, self.c_hat, self.frequency_hz)
        return float(pair.gain), float(pair.delay)

    def _interval_samples(self) -> int:
        """T_c in samples: the configured interval, or T_s + T_d from (29)."""
        interval = self.config.correction.interval
        if interval == 0:
            from .spectrum import correction_interval, coupled_spectrum, settling_time

            nominal = self.config.nominal
            spectrum = coupled_spectrum(nominal.primary, nominal.absorber, self.gain,
                                        self.delay)
            settle = settling_time(spectrum.spectral_abscissa,
                                   self.config.thresholds.settle_fraction)
            if not math.isfinite(settle):
                # The nominal model calls the pair in force unstable; the safety routine
                # watches the real loop, so only wait long enough to see it.
                settle = 10.0 * self.config.correction.cycles_per_window / self.frequency_hz
            interval = correction_interval(settle, self.config.correction.cycles_per_window,
                                           self.frequency_hz)
        return max(1, round(interval * self.sample_rate_hz))

    def _correct(self, sample: int, xp: np.ndarray, xa: np.ndarray) -> Decision:
        config = self.config
        kind = EventKind.CORRECTION
        if config.nominal.frequency_hz == 0 and not self._tracking:
            failure = self._detect(xa)
            if failure is not None:
                self._correction_sample = sample + self._monitor_spacing()
                return self._finish(sample, kind, State.INOPERABLE, failure,
                                    rms_p=rms(xp), rms_a=rms(xa))
        rms_p, rms_a = self._windows(xp, xa)
        thresholds = config.thresholds
        # The noise floor (32) first: below it there is nothing to correct, and the
        # steady-state measure (30) of a noisy residual is large by the noise alone
        # (about sqrt(2) noise / RMS on the waveform), so (30) would wait for ever.
        if rms_p < thresholds.lower:
            if self._undo is not None:  # the last step reached the floor: it stays
                self._undo, self._reverts_in_a_row = None, 0
                self._undo_model = None
            reason = f'RMS(x_p) {rms_p:.3g} m below the noise floor {thresholds.lower:.3g} m (32)'
            if self._steps_done:
                self._correction_sample = None
                reason += '; no steps left'
            else:
                self._correction_sample = sample + self._interval_samples()
            return self._finish(sample, kind, State.HOLDING_NOISE_FLOOR, reason, rms_p=rms_p,
                                rms_a=rms_a)
        assessment = self._free_assessment
        if assessment is not None and assessment.growing:
            # The window holds a growing free response: G^ (22) would measure a
            # transient, not the steady state. Look again one period later, unless it
            # has kept growing for a whole T_c: by (29) the free part of a stable pair
            # has decayed to settle_fraction in that time, so this pair is not stable.
            if self._growing_since is None:
                self._growing_since = sample
            waited = sample - self._growing_since
            if waited >= self._interval_samples():
                return self._diverging(
                    sample, f'free response still growing ({assessment.growth_rate:.3g} '
                    f'1/s) after {waited / self.sample_rate_hz:.3g} s, a whole '
                    'correction interval', xp, xa)
            self._correction_sample = sample + max(1, round(self._period_samples()))
            return self._finish(
                sample, kind, State.WAITING_STEADY_STATE,
                f'free response still growing ({assessment.growth_rate:.3g} 1/s)',
                rms_p=rms_p, rms_a=rms_a)
        self._growing_since = None
        period = self._period_samples()
        measure = (harmonic_cycle_mismatch
                   if thresholds.steady_state_measure is SteadyStateMeasure.HARMONIC
                   else cycle_mismatch)
        what = f'{thresholds.steady_state_measure.value} cycle mismatch'
        if self._frequency_moves():
            # Tracking while f^ moves: the pair follows it, so x_p's cycles differ by the
            # change of the forced residual, and (30)'s comparison of cycles does not
            # hold. What (22) needs is that the window's free part is small.
            mismatch, what = free_part(xp[-self._window_samples():], self.sample_rate_hz,
                                       self.frequency_hz), 'free part of x_p'
        else:
            mismatch = measure(xp[-(2 * math.ceil(period) + 2):], period)
        if not mismatch <= thresholds.steady_state:
            self._correction_sample = sample + max(1, round(period))
            return self._finish(
                sample, kind, State.WAITING_STEADY_STATE,
                f'not in steady state: {what} {mismatch:.3g} > '
                f'{thresholds.steady_state:.3g} (30)', rms_p=rms_p, rms_a=rms_a)
        undo, self._undo = self._undo, None
        undo_model, self._undo_model = self._undo_model, None
        growth = config.safety.revert_growth
        moved = self._moved_since_step()
        if (undo is not None and growth > 0 and rms_p > growth * undo.rms_x_p
                and moved is None):
            # The steady residual after the step is larger than the one it was computed
            # from: the step did not shrink |Dk|, |Dc| (19), e.g. a window disturbed in
            # a way (30) did not see. Back to the pair before it; a later step starts
            # again from fresh windows, unless this was the last step allowed or the
            # previous attempt was undone too.
            self.k_hat, self.c_hat, self.gain, self.delay = (undo.k_hat, undo.c_hat, undo.gain,
                                                             undo.delay)
            self._reverted_model, self._model = self._model, undo_model
            self.step -= 1
            self._growth.clear()
            self._restart_free_response(sample)
            self._reverted = undo
            self._reverts_in_a_row += 1
            reason = (f'step {self.step + 1} undone: RMS(x_p) {rms_p:.3g} m after it, '
                      f'{rms_p / undo.rms_x_p:.3g}x the {undo.rms_x_p:.3g} m it was computed from '
                      f'(> {growth:g})')
            if self._steps_done or self._reverts_in_a_row >= MAX_REVERTS_IN_A_ROW:
                self._correction_sample = None
                reason += ('; no steps left' if self._steps_done else
                           f'; {self._reverts_in_a_row} steps undone in a row: no more steps')
            else:
                self._correction_sample = sample + self._interval_samples()  # (29), this pair
            return self._finish(sample, kind, State.REVERTED, reason, rms_p=rms_p, rms_a=rms_a,
                                changed=True)
        missed = self._missed_commands_in_window(sample) if self._missed_reports else None
        if missed is not None:
            # Too many commands missed in the window: no step from it, and the step in
            # force is kept only on a clean window (undoing it goes back to a pair that
            # held, so that is judged on any window, above). Look again one period later.
            self._undo, self._undo_model = undo, undo_model
            self._correction_sample = sample + max(1, round(period))
            return self._finish(sample, kind, State.WAITING_STEADY_STATE, missed, rms_p=rms_p,
                                rms_a=rms_a)
        if undo is not None:
            self._reverts_in_a_row = 0  # the step is kept
        if self._steps_done:
            self._correction_sample = None
            return self._finish(
                sample, kind, State.HOLDING,
                f'no steps left; the last step kept (RMS(x_p) {rms_p:.3g} m after it)',
                rms_p=rms_p, rms_a=rms_a)
        self._correction_sample = sample + self._interval_samples()
        if not rms_p <= thresholds.upper * rms_a:
            return self._finish(
                sample, kind, State.HOLDING,
                f'RMS(x_p)/RMS(x_a) = {rms_p / rms_a if rms_a else math.inf:.3g} above '
                f'{thresholds.upper:.3g} (31)',
                rms_p=rms_p, rms_a=rms_a)
        window = self._window_samples()
        nominal = config.nominal
        analysis_hz = self.frequency_hz
        if self._model is not None:
            # Tracking: G^ (22) at the window's centre frequency, and the step from the
            # totals the model (T3) stands for there.
            if math.isfinite(self.frequency_rate_hz_per_s):
                analysis_hz -= self.frequency_rate_hz_per_s * 0.5 * window / self.sample_rate_hz
            self.k_hat, self.c_hat = self._model.equivalent_totals(analysis_hz,
                                                                   nominal.absorber_mass)
        g_measured = measured_transfer(xa[-window:], xp[-window:], self.sample_rate_hz,
                                       analysis_hz)
        if config.correction.strategy is Strategy.SINGLE_STEP:
            result = single_step(g_measured, self.gain, self.delay, nominal.absorber_mass,
                                 nominal.ground_stiffness, nominal.ground_damping,
                                 analysis_hz)
        else:
            result = recursive_step(g_measured, self.k_hat, self.c_hat,
                                    nominal.absorber_stiffness, nominal.absorber_damping,
                                    analysis_hz)
        values = (result.k_hat, result.c_hat, result.dk, result.dc)
        if not all(math.isfinite(v) for v in values):
            return self._finish(sample, kind, State.INOPERABLE,
                                'the step is not a number (no excitation? G^ = 0 or inf)',
                                rms_p=rms_p, rms_a=rms_a, g_measured=g_measured,
                                dk=result.dk, dc=result.dc)
        tiny = 1e-300  # an undamped nominal absorber has c^ = 0
        relative_step = max(abs(result.dk) / max(abs(self.k_hat), tiny),
                            abs(result.dc) / max(abs(self.c_hat), tiny))
        if relative_step < thresholds.converged_step:
            return self._finish(
                sample, kind, State.CONVERGED,
                f'step {relative_step:.3g} relative, below {thresholds.converged_step:.3g}',
                rms_p=rms_p, rms_a=rms_a, g_measured=g_measured, dk=result.dk, dc=result.dc)
        previous = (self.k_hat, self.c_hat)
        previous_model = self._model
        self.k_hat, self.c_hat = result.k_hat, result.c_hat  # (18)
        if self._model is not None:  # the step's point of (T3), and the model refitted
            omega = 2.0 * math.pi * analysis_hz
            phasor = complex(result.k_hat - nominal.absorber_mass * omega * omega,
                             omega * result.c_hat)  # (12) with the corrected totals
            step = complex(result.dk, omega * result.dc)
            self._model = self._model.with_point(PhasorPoint(
                analysis_hz, phasor, max(STEP_UNCERTAINTY * abs(step),
                                         POINT_RESOLUTION * abs(phasor))))
        try:
            gain, delay = self._tuned()  # (20)
        except ValueError as err:
            self.k_hat, self.c_hat = previous
            self._model = previous_model
            return self._finish(sample, kind, State.INOPERABLE, f'cannot retune: {err}',
                                rms_p=rms_p, rms_a=rms_a, g_measured=g_measured,
                                dk=result.dk, dc=result.dc)
        self._undo = UndoPoint(*previous, self.gain, self.delay, rms_p)
        self._undo_model = previous_model
        self._step_hz = analysis_hz
        self.gain, self.delay = gain, delay
        self.step += 1
        self._taken += 1
        self._growth.clear()
        self._restart_free_response(sample)
        max_steps = config.correction.max_steps
        reason = f'step {self.step}: dk = {result.dk:.4g} N/m, dc = {result.dc:.4g} N s/m'
        if config.correction.strategy is Strategy.SINGLE_STEP or (
                max_steps and self._taken >= max_steps):
            self._steps_done = True  # one more correction event: the revert check
            reason += ' (last step)'
        self._correction_sample = sample + self._interval_samples()
        return self._finish(sample, kind, State.CORRECTING, reason, rms_p=rms_p, rms_a=rms_a,
                            g_measured=g_measured, dk=result.dk, dc=result.dc, changed=True)

    def note_missed_commands(self, first_sample: int, last_sample: int, missed: int) -> None:
        """Note that the rig missed ``missed`` commands over ``first_sample``-``last_sample``.

        The range includes both ends. A missed command is one the target did not have
        in time, so it held the last one (the bridge's ``target_missed_samples``,
        samples flagged COMMAND_MISSED). The reports come in order, each after the one
        before (a driver reports what it learns between events); a correction attempt
        whose window of (22) the reports put above ``safety.max_missed_fraction`` takes
        no step (state WAITING_STEADY_STATE, tried again one period later). A decision
        depends only on the reports noted before its event, so a replay that notes them
        in the same order decides the same. Without reports (offline) nothing changes.

        Raises
        ------
        ValueError
            If the range is empty, overlaps the previous report, or ``missed`` is not
            between 0 and its length.
        """
        first, last, count = int(first_sample), int(last_sample), int(missed)
        previous = self._missed_reports[-1][1] if self._missed_reports else -1
        if not (0 <= first <= last and first > previous and 0 <= count <= last - first + 1):
            msg = (f'missed commands: {count} of samples {first}-{last} (after a report up to '
                   f'sample {previous}): need 0 <= first <= last after it and 0 <= missed <= '
                   'last - first + 1')
            raise ValueError(msg)
        self._missed_reports.append((first, last, count))

    def _missed_commands_in_window(self, sample: int) -> str | None:
        """Why the window of (22) ending at ``sample`` is not used, or None if it may be.

        The commands missed in the window are estimated from the reports: each report's
        misses spread evenly over its range (a report does not say where they fell), the
        share of the range inside the window counted, and the samples of the window no
        report covers yet (reports lag the data) missed at the newest report's rate.
        Above ``safety.max_missed_fraction`` of the window the step is not taken, and
        neither when the newest report ends more than its own length before the window.
        """
        reports = self._missed_reports
        length = min(self._window_samples(), sample + 1)
        start = sample - length + 1
        while len(reports) > 1 and reports[0][1] < start:  # later windows start later
            reports.popleft()
        newest_first, newest_last, newest_missed = reports[-1]
        newest_length = newest_last - newest_first + 1
        if newest_last + newest_length < start:
            return (f'missed commands not reported for the window (samples {start}-{sample}; '
                    f'the last report ends at sample {newest_last}): no step from it')
        missed, covered = 0.0, 0
        for first, last, count in reports:
            inside = min(last, sample) - max(first, start) + 1
            if inside > 0:
                missed += count * inside / (last - first + 1)
                covered += inside
        missed += (length - covered) * newest_missed / newest_length
        bound = self.config.safety.max_missed_fraction
        if not missed > bound * length:
            return None
        return (f'{missed:.4g} of the {length} commands of the window (samples {start}-'
                f'{sample}) missed, {100.0 * missed / length:.3g} % by the reports up to sample '
                f'{newest_last}, above safety.max_missed_fraction {100.0 * bound:.3g} %: no '
                'step from it')

    def _moved_since_step(self) -> float | None:
        """How far f^ moved since the step in force was measured [Hz], if beyond a band.

        Tracking only: the residual after a step is then not comparable with the one
        it was computed from (a frequency change is not a parameter error), so the
        undo check (revert_growth) does not judge it. None if it did not move so far.
        """
        if not self._tracking or not math.isfinite(self._step_hz):
            return None
        moved = abs(self.frequency_hz - self._step_hz)
        return moved if moved > self.config.tracking.band * self._step_hz else None

    def _restart_free_response(self, sample: int) -> None:
        """Start the free response of the pair that applies from ``sample + 1``."""
        self._growing_since = None
        if self._free is not None:
            self._free.start_segment(sample + 1)

    def _nominal_model_abscissa(self, gain: float, delay: float) -> float | None:
        """Rightmost real part of (5) on the nominal model for the pair as applied [1/s].

        The zero-order hold adds T/2 to the delay. None if the spectrum cannot be had.
        Computed once per pair (the switch-on asks twice).
        """
        if self._model_pair is not None and self._model_pair[:2] == (gain, delay):
            return self._model_pair[2]
        nominal = self.config.nominal
        sigma = nominal_model_abscissa(nominal.primary, nominal.absorber, gain,
                                       delay + 0.5 / self.sample_rate_hz)
        self._model_pair = (gain, delay, sigma)
        return sigma

    def _predicted_decay(self, gain: float, delay: float) -> str | None:
        """Why the nominal model rejects the nominal pair, or None if it accepts it.

        The rightmost root of (5) on the nominal plant for the pair as the sampled loop
        applies it must have a real part below -``safety.model_margin``. Only the
        switch-on is checked: a corrected pair compensates the errors of the nominal
        model, so that model cannot judge it (its free response is watched instead).
        """
        safety = self.config.safety
        if not safety.model_check:
            return None
        sigma = self._nominal_model_abscissa(gain, delay)
        if sigma is None or sigma < -safety.model_margin:
            return None  # without a prediction the measured free response decides
        return (f'the nominal model predicts a rightmost root of (5) at {sigma:.3g} 1/s for '
                f'g = {gain:.4g} N/m, tau = {delay * 1e3:.4g} ms (needed below '
                f'{0.0 - safety.model_margin:.3g} 1/s)')

    def _warn_interval(self) -> None:
        """Warn when the configured T_c is shorter than (29) for the nominal pair."""
        interval = self.config.correction.interval
        if interval == 0 or self.config.correction.strategy is Strategy.OFF:
            return
        from .spectrum import correction_interval, settling_time

        sigma = self._nominal_model_abscissa(self.gain, self.delay)
        if sigma is None:
            return
        needed = correction_interval(settling_time(sigma, self.config.thresholds.settle_fraction),
                                     self.config.correction.cycles_per_window, self.frequency_hz)
        if interval < needed:
            self.warnings.append(
                f'correction.interval {interval:g} s is shorter than T_c (29) = {needed:.3g} s '
                f'of the nominal pair on the nominal model (rightmost root {sigma:.3g} 1/s): '
                'steps may be computed from transients')

    def _diverging(self, sample: int, why: str, xp: np.ndarray, xa: np.ndarray) -> Decision:
        """Undo the step in force, or stop the DR: the free response diverges."""
        undo = self._undo
        if undo is None:
            return self._safety_stop(sample, why)
        moved = self._moved_since_step()
        if moved is not None:
            # Tracking, and f^ moved since the step: the pair before it held at another
            # frequency, so going back to its model is no known-good pair here.
            return self._safety_stop(sample, f'{why} (f^ moved {moved * 1e3:.3g} mHz since '
                                     'the step in force: no pair known to hold here)')
        # The pair before the step held without diverging: go back to it, take no more.
        self._undo = None
        self.k_hat, self.c_hat, self.gain, self.delay = (undo.k_hat, undo.c_hat, undo.gain,
                                                         undo.delay)
        self._reverted_model, self._model = self._model, self._undo_model
        self._undo_model = None
        self.step -= 1
        self._growth.clear()
        self._restart_free_response(sample)
        self._reverted = undo
        self._steps_done = True
        self._correction_sample = None
        rms_p, rms_a = self._windows(xp, xa)
        return self._finish(sample, EventKind.MONITOR, State.REVERTED,
                            f'step {self.step + 1} undone: {why}; no more steps',
                            rms_p=rms_p, rms_a=rms_a, changed=True)

    # ----------------------------------------------------------------- manual control
    def manual_pair(self, sample: int, gain: float, delay: float, enabled: bool,
                    who: str = 'by hand') -> Decision:
        """Take note of a pair set on the controller by someone else, from ``sample + 1``.

        Adaptation pauses (state MANUAL: no switch-on, no correction, no step undone)
        until :meth:`resume`; the monitoring goes on, and the safety routine judges the
        new pair from its own change (a free response that diverges stops the DR). The
        next event stays where it was, or is one window on if there was none.

        Returns
        -------
        Decision
            State MANUAL, ``pair_changed`` False (the driver need not apply it: it is in
            force already), the pair as set.
        """
        self._stop_pending = None
        self._before = None
        self._undo = None
        self._undo_model = None
        self._dr_on_sample = None
        self._correction_sample = None
        self._growth.clear()
        self.gain, self.delay, self.enabled = float(gain), float(delay), bool(enabled)
        self._watch_from(sample)
        reason = (f'pair set {who} on the controller (g = {self.gain:.6g} N/m, '
                  f'tau = {self.delay * 1e3:.6g} ms, enabled = {self.enabled}): adaptation '
                  'paused until resumed; the safety routine watches the new pair')
        return self._asynchronous(sample, State.MANUAL, reason, changed=False)

    def resume(self, sample: int) -> Decision:
        """End a manual override at ``sample``: the supervisor's own pair again.

        The pair tuned by (8) from the current k^, c^ (the one the corrections build on)
        is applied from ``sample + 1``, and the corrections go on one T_c later.

        Raises
        ------
        ValueError
            If adaptation is not paused, or f^ is not known yet (no pair to go back to).
        """
        if self.state is not State.MANUAL:
            msg = f'adaptation is not paused (state {self.state.name.lower()})'
            raise ValueError(msg)
        if math.isnan(self.frequency_hz):
            msg = 'f^ is not known yet: no tuned pair to resume with'
            raise ValueError(msg)
        self._before = self._snapshot()
        self._resumed_at = sample
        self.gain, self.delay = self._tuned()  # (8), (20)
        self.enabled = True
        self._growth.clear()
        self._watch_from(sample)
        if self.config.correction.strategy is Strategy.OFF or self._steps_done:
            state = State.OFF if self.config.correction.strategy is Strategy.OFF else State.HOLDING
        else:
            state = State.WAITING_STEADY_STATE
            self._correction_sample = sample + self._interval_samples()
        return self._asynchronous(sample, state, 'adaptation resumed: the pair of k^, c^ '
                                  '(8) again', changed=True)

    def _new_free_response(self) -> FreeResponseMonitor:
        """Build the free-response monitor, its first reference the passive peak."""
        safety = self.config.safety
        monitor = FreeResponseMonitor(
            self.sample_rate_hz, self.frequency_hz, growth_factor=safety.growth_factor,
            min_periods=safety.growth_periods, floor=safety.free_response_floor,
            max_amplification=safety.max_amplification)
        monitor.set_passive_peak(self._passive_peak)
        return monitor

    def _snapshot(self, enabled: bool | None = None) -> Snapshot:
        """Return what :meth:`refuse` restores: the pair, the estimates, the step counts."""
        return Snapshot(self.gain, self.delay, self.enabled if enabled is None else enabled,
                        self.k_hat, self.c_hat, self.step, self._taken, self._steps_done,
                        self._reverts_in_a_row)

    def _watch_from(self, sample: int) -> None:
        """Watch the free response of a pair that some driver applies from ``sample + 1``."""
        if (self.config.safety.divergence_test is DivergenceTest.FREE_RESPONSE
                and not math.isnan(self.frequency_hz)):
            if self._free is None:
                self._free = self._new_free_response()
            self._restart_free_response(sample)

    def _asynchronous(self, sample: int, state: State, reason: str, *,
                      changed: bool) -> Decision:
        """Make a decision between events (the schedule's next event is kept, if any)."""
        following = self.next_event_sample
        decision = self._finish(sample, EventKind.MONITOR, state, reason, rms_p=math.nan,
                                rms_a=math.nan, changed=changed)
        if following > sample and (self._correction_sample is None
                                   or following <= self._correction_sample):
            self.next_event_sample = following
            decision = decision._replace(next_event_sample=following)
        self._last_event = sample
        return decision

    def refuse(self, decision: Decision, why: str, not_before: int = 0) -> Decision:
        """Hold the previous pair: the driver could not apply ``decision``'s pair.

        Restores the pair, the estimates and the step count from before the decision
        (the schedule goes on) and returns the decision to report instead: state
        HOLDING, ``pair_changed`` False, the reason saying why.

        A safety stop is never given up: the supervisor stays stopped, reports the stop
        as not applied (``enabled`` True, what is in force) and asks for it again at the
        next window (or at ``not_before``, the first sample the driver can still decide
        at, if that is later), until it is applied.
        """
        if (not decision.pair_changed or self._before is None
                or decision.sample != self._last_event):
            msg = 'refuse() takes the last decision, and only one that changed the pair'
            raise ValueError(msg)
        if decision.sample == self._resumed_at:
            # A refused resume: still paused, with the pair set by hand.
            before = self._before
            self.gain, self.delay, self.enabled = before.gain, before.delay, before.enabled
            self._before = None
            self._correction_sample = None
            self.state = State.MANUAL
            return decision._replace(
                state=State.MANUAL, reason=f'resume not applied ({why}); still paused',
                gain=self.gain, delay=self.delay, enabled=self.enabled, pair_changed=False)
        if decision.state is State.SAFETY_STOP:
            self._before = None
            self._stop_pending = decision.reason.removesuffix(' (asked again)')
            self.next_event_sample = max(decision.sample + self._monitor_spacing(),
                                         not_before)
            return decision._replace(
                reason=f'{decision.reason}; NOT APPLIED ({why}): asked again at sample '
                f'{self.next_event_sample}', enabled=True, pair_changed=False,
                next_event_sample=self.next_event_sample)
        before = self._before
        self.gain, self.delay, self.enabled = before.gain, before.delay, before.enabled
        self.k_hat, self.c_hat, self.step = before.k_hat, before.c_hat, before.step
        self._taken, self._steps_done = before.taken, before.steps_done
        self._reverts_in_a_row = before.reverts_in_a_row
        self._before = None
        self._model, self._tuned_at_hz = self._before_tracking
        if decision.state is State.REVERTED:  # the step stays in force: check it again
            self._undo = self._reverted
            self._undo_model = self._reverted_model
            if self._correction_sample is None:
                self._correction_sample = decision.sample + self._interval_samples()
        else:
            self._undo = None  # a refused step was never in force
            self._undo_model = None
        if decision.kind is EventKind.DR_ON:
            self._correction_sample = None  # no corrections of a DR that is not on
        self.state = State.HOLDING
        return decision._replace(
            state=State.HOLDING, reason=f'pair not applied ({why}); holding the previous pair',
            step=self.step, gain=self.gain, delay=self.delay, enabled=self.enabled,
            pair_changed=False, k_hat=self.k_hat, c_hat=self.c_hat)

    def _safety_stop(self, sample: int, why: str) -> Decision:
        self.enabled = False
        self._dr_on_sample = None
        self._correction_sample = None
        return self._finish(sample, EventKind.MONITOR, State.SAFETY_STOP,
                            f'safety stop: {why}', rms_p=math.nan, rms_a=math.nan,
                            changed=True, final=True)

    def _finish(self, sample: int, kind: EventKind, state: State, reason: str, *,
                rms_p: float, rms_a: float, g_measured: complex = NAN_COMPLEX,
                dk: float = math.nan, dc: float = math.nan, changed: bool = False,
                final: bool = False) -> Decision:
        """Record the new state, schedule the next event and build the decision."""
        changing = state in (State.CORRECTING, State.REVERTED)
        if changing and self._correction_sample is None:
            self.state = State.HOLDING  # what the monitors report after the last change
        elif changing:
            self.state = State.WAITING_STEADY_STATE
        else:
            self.state = state
        if final:
            next_event = -1
        else:
            candidates = [sample + self._monitor_spacing()]
            if self._dr_on_sample is not None:
                candidates.append(self._dr_on_sample)
            if self._correction_sample is not None:
                candidates.append(self._correction_sample)
            next_event = min(candidates)
        self.next_event_sample = next_event
        # Positional, in the field order of Decision (keywords cost twice as much here).
        return _new_decision(Decision, (
            sample, sample / self.sample_rate_hz, kind, state, reason, self.step, self.gain,
            self.delay, self.enabled, changed, self.k_hat, self.c_hat, dk, dc, g_measured,
            rms_p, rms_a, self.frequency_hz, next_event, self.frequency_std_hz,
            self.frequency_rate_hz_per_s))
