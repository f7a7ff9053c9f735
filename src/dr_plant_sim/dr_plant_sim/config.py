"""Validated configuration of the plant simulator (the ``plant_sim`` parameters).

The field names are the ROS parameter names of the ``plant_sim`` node: nested models map
to dotted names (``primary.mass``, ``absorber.ground_stiffness``, ...), so the same YAML
parameter file configures the node and the offline tools. Units are SI.

Every model is frozen; a bad value raises :class:`pydantic.ValidationError`, which the
edges (the scenario loader, the nodes' on-set callbacks) turn into a message naming the
dotted field and the allowed range.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Literal

from dr_common.parameters import Frozen as Frozen  # the models' base, re-exported
from pydantic import Field, field_validator, model_validator

#: A finite float (NaN and +-inf rejected).
Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class ChainConfig(Frozen):
    """Extra masses behind the primary (MDOF primary, physics reference Appendix B).

    Mass ``masses[i]`` is joined to the mass before it (the primary for ``i = 0``) by a
    spring ``stiffnesses[i]`` [N/m] and a damper ``dampings[i]`` [N s/m]. Empty lists
    give the 2DOF plant.
    """

    #: m_1 .. m_n [kg]: the extra primary masses, in order from the primary (Appendix B).
    masses: tuple[Positive, ...] = ()
    #: Spring [N/m] joining each chain mass to the mass before it (the primary for the
    #: first); one per mass.
    stiffnesses: tuple[NonNegative, ...] = ()
    #: Damper [N s/m] joining each chain mass to the mass before it (the primary for the
    #: first); one per mass.
    dampings: tuple[NonNegative, ...] = ()

    @model_validator(mode='after')
    def _same_lengths(self) -> ChainConfig:
        n = len(self.masses)
        if len(self.stiffnesses) != n or len(self.dampings) != n:
            msg = (
                'masses, stiffnesses and dampings must have the same length '
                f'(got {n}, {len(self.stiffnesses)}, {len(self.dampings)})'
            )
            raise ValueError(msg)
        return self


class PrimaryConfig(Frozen):
    """The primary structure: m_p [kg], k_p [N/m] to ground, c_p [N s/m] to ground."""

    #: m_p [kg]: mass of the primary structure (eq. 1b).
    mass: Positive = 2.0
    #: k_p [N/m]: stiffness from the primary to ground (eq. 1b).
    stiffness: NonNegative = 8000.0
    #: c_p [N s/m]: damping from the primary to ground (eq. 1b).
    damping: NonNegative = 4.0
    #: Extra masses behind the primary (MDOF primary, Appendix B); empty lists: 2DOF.
    chain: ChainConfig = ChainConfig()


class AbsorberConfig(Frozen):
    """The absorber: m_a, coupling k_a, c_a to the primary, grounded k_g, c_g (eq. 1a)."""

    #: m_a [kg]: mass of the absorber (eq. 1a).
    mass: Positive = 0.5
    #: k_a [N/m]: stiffness of the spring coupling the absorber to the primary (eq. 1a).
    stiffness: NonNegative = 800.0
    #: c_a [N s/m]: damping of the damper coupling the absorber to the primary (eq. 1a).
    damping: NonNegative = 1.5
    #: k_g [N/m]: grounded stiffness of the absorber (its bearings on the frame, eq. 1a).
    ground_stiffness: NonNegative = 50.0
    #: c_g [N s/m]: grounded damping of the absorber (its bearings on the frame, eq. 1a).
    ground_damping: NonNegative = 0.3

    @property
    def total_stiffness(self) -> float:
        """Return the total stiffness k = k_a + k_g [N/m]."""
        return self.stiffness + self.ground_stiffness

    @property
    def total_damping(self) -> float:
        """Return the total damping c = c_a + c_g [N s/m]."""
        return self.damping + self.ground_damping


class FrequencyProfileConfig(Frozen):
    """Knots (T_i, F_i) of a piecewise-linear excitation frequency (empty: none).

    With ``frequency_hz`` = f_0 the instantaneous frequency runs through the knots
    (0, f_0), (T_1, F_1), ..., (T_n, F_n) in straight lines and stays F_n after T_n; the
    phase is continuous (a step is two knots close together). See
    :mod:`dr_plant_sim.excitation`.
    """

    #: T_1 .. T_n [s]: knot times of the excitation frequency profile, > 0 and strictly
    #: increasing (the profile starts from excitation.frequency_hz at t = 0); empty: none.
    times: tuple[Positive, ...] = ()
    #: F_1 .. F_n [Hz]: the excitation frequency at each knot time, > 0; linear between
    #: knots, F_n after the last; one per knot time.
    frequencies_hz: tuple[Positive, ...] = ()

    @model_validator(mode='after')
    def _knots(self) -> FrequencyProfileConfig:
        if len(self.frequencies_hz) != len(self.times):
            msg = ('times and frequencies_hz must have the same length, one frequency per '
                   f'knot time (got {len(self.times)} and {len(self.frequencies_hz)})')
            raise ValueError(msg)
        for i in range(1, len(self.times)):
            if not self.times[i] > self.times[i - 1]:
                msg = (f'times must strictly increase (times[{i}] = {self.times[i]} s '
                       f'after times[{i - 1}] = {self.times[i - 1]} s); a step is two '
                       'knots a short time apart')
                raise ValueError(msg)
        return self


class ExcitationConfig(Frozen):
    """Harmonic force f(t) = amplitude sin(phi(t)) on the primary [N].

    phi(t) = 2 pi int_0^t f_i with a piecewise-linear instantaneous frequency f_i that
    starts from ``frequency_hz`` at t = 0: constant; a linear sweep f_0 + rho t
    (``sweep_rate_hz_per_s``, physics reference Appendix A); or through the knots of
    ``frequency_profile``. One representation serves all three:
    :mod:`dr_plant_sim.excitation`.
    """

    #: Amplitude a [N] of the harmonic force f(t) = a sin(phi(t)) on the primary (eq. 1b).
    amplitude: Finite = 2.0
    #: f_0 [Hz]: the real excitation frequency at t = 0 (for ever unless it sweeps or
    #: frequency_profile has knots).
    frequency_hz: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 7.5
    #: rho [Hz/s]: rate of a linear sweep, f(t) = f_0 + rho t (Appendix A); 0 = constant.
    #: Shorthand for a one-segment profile; must be 0 when frequency_profile has knots.
    sweep_rate_hz_per_s: Finite = 0.0
    #: Knots of a piecewise-linear excitation frequency from frequency_hz at t = 0.
    frequency_profile: FrequencyProfileConfig = FrequencyProfileConfig()

    @model_validator(mode='after')
    def _one_kind_of_drift(self) -> ExcitationConfig:
        if self.frequency_profile.times and self.sweep_rate_hz_per_s != 0.0:
            msg = ('sweep_rate_hz_per_s must be 0 when frequency_profile has knots (got '
                   f'{self.sweep_rate_hz_per_s} Hz/s): write the sweep as knots instead')
            raise ValueError(msg)
        return self

    @property
    def is_constant(self) -> bool:
        """True when the frequency is frequency_hz for ever."""
        return self.sweep_rate_hz_per_s == 0.0 and not self.frequency_profile.times

    def frequency_at(self, time_s: float) -> float:
        """Instantaneous frequency at ``time_s`` [Hz]."""
        from .excitation import instantaneous_frequency_hz

        return float(instantaneous_frequency_hz(self, time_s))

    def phase_at(self, time_s: float) -> float:
        """Phase phi(t) [rad]."""
        from .excitation import excitation_phase

        return float(excitation_phase(self, time_s))


class ActuatorConfig(Frozen):
    """How the actuator realises a commanded force (error (b) of the physics reference).

    The realised force is ``clip(gain_scale * u_cmd(t - extra_delay), +-max_force)``
    with ``u_cmd`` the zero-order-held command; ``max_force = 0`` means no limit.
    """

    #: kappa_g: factor on the commanded force, g~ = kappa_g g (error (b)); 1 = exact.
    gain_scale: Positive = 1.0
    #: tau_loop [s]: the realised force lags the zero-order-held command by this, so
    #: tau~ = tau + tau_loop (error (b)); the hold itself adds about T/2 more.
    extra_delay: NonNegative = 0.0
    #: The realised force is clipped to +-max_force [N] (after gain_scale); 0 = no limit.
    max_force: NonNegative = 0.0


class SensorConfig(Frozen):
    """Displacement sensors: additive Gaussian noise [m, std] then quantisation [m].

    ``resolution = 0`` means no quantisation.
    """

    #: Standard deviation [m] of the Gaussian noise added to each measured x_p and x_a.
    noise_std: NonNegative = 0.0
    #: Quantisation step [m] of the measured x_p and x_a (after the noise); 0 = none.
    resolution: NonNegative = 0.0


class LockstepConfig(Frozen):
    """How the ``plant_sim`` node runs a lockstep experiment (wall-clock seconds)."""

    #: A command that does not arrive within this time is an error [s].
    command_timeout: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 10.0
    #: Wait at most this long for the subscribers and the controller at start [s].
    start_timeout: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 60.0
    #: Start only when this many subscribers listen to ``displacements``.
    expected_subscribers: Annotated[int, Field(ge=1, le=100)] = 1
    #: Start only when these nodes also run, by name, in this node's namespace (empty:
    #: none); a subscriber count alone is met by any listener (an echo of displacements).
    wait_for_nodes: list[str] = ['dr_controller', 'adaptation_supervisor']

    @field_validator('wait_for_nodes')
    @classmethod
    def _node_names(cls, names: list[str]) -> list[str]:
        for name in names:
            if not (name and (name[0].isalpha() or name[0] == '_')
                    and all(c.isalnum() or c == '_' for c in name)):
                msg = (f'{name!r} is not a ROS node name (letters, digits and _, not '
                       "starting with a digit; the namespace is this node's own)")
                raise ValueError(msg)
        return names
    #: Publish /clock (the sample time) every this many samples [samples].
    clock_every: Annotated[int, Field(ge=1, le=1_000_000)] = 10
    #: Until the run's first command arrives: every this long (within
    #: ``command_timeout``), a new reader of ``actuation``, then sample 0 again, which
    #: the controller answers again [s] (0: never). A plant restarted after a crash was
    #: seen to get no command through its first reader.
    start_retry: Annotated[float, Field(ge=0.0, le=3600.0, allow_inf_nan=False)] = 1.0


class PlantSimConfig(Frozen):
    """All ``plant_sim`` parameters of a scenario.

    ``mode``, ``lockstep`` and ``exit_when_done`` concern the node only.
    """

    #: The real primary structure: m_p, k_p, c_p and the optional chain (eq. 1b).
    primary: PrimaryConfig = PrimaryConfig()
    #: The real absorber: m_a, coupling k_a, c_a and grounded k_g, c_g (eq. 1a).
    absorber: AbsorberConfig = AbsorberConfig()
    #: The harmonic excitation force f(t) on the primary.
    excitation: ExcitationConfig = ExcitationConfig()
    #: How the actuator realises the commanded force u (error (b)).
    actuator: ActuatorConfig = ActuatorConfig()
    #: Noise and quantisation of the displacement sensors.
    sensor: SensorConfig = SensorConfig()
    #: f_s [Hz]: sample k is measured at t_k = k / f_s and its command held until t_{k+1};
    #: the same in every node of a scenario.
    sample_rate_hz: Annotated[float, Field(gt=0.0, le=1.0e6, allow_inf_nan=False)] = 1000.0
    #: Simulated time of the run [s]: round(duration f_s) samples.
    duration: Positive = 50.0
    #: Seed of the sensor noise (numpy.random.default_rng): same seed, same noise.
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    #: lockstep: the plant waits for the command answering each sample (deterministic);
    #: realtime: a wall-clock loop at f_s applies the newest command it has.
    mode: Literal['lockstep', 'realtime'] = 'lockstep'
    #: Start-up waits (both modes), the lockstep command timeout and the /clock rate.
    lockstep: LockstepConfig = LockstepConfig()
    #: The node exits after the last sample (lockstep) or after ``duration`` (realtime).
    exit_when_done: bool = True

    @field_validator('duration')
    @classmethod
    def _not_absurd(cls, value: float) -> float:
        if value > 1.0e7:
            msg = f'must be at most 1e7 s (got {value})'
            raise ValueError(msg)
        return value

    @property
    def sample_period(self) -> float:
        """T = 1 / sample_rate_hz [s]."""
        return 1.0 / self.sample_rate_hz

    @property
    def n_samples(self) -> int:
        """Number of samples in ``duration`` (k = 0 .. n_samples - 1)."""
        return int(round(self.duration * self.sample_rate_hz))


def load_plant_config(path: str | Path, overrides: Iterable[str] = ()) -> PlantSimConfig:
    """Read the ``plant_sim`` section of a scenario file, validated (for plant-side tools).

    ``overrides`` are ``plant_sim.dotted.name=value`` items. Raises
    :class:`dr_common.parameters.ParameterError` naming the field.
    """
    from dr_common.parameters import (
        ParameterError,
        apply_overrides,
        read_parameter_file,
        section_parameters,
        validate,
    )

    document = apply_overrides(read_parameter_file(path), overrides, ['plant_sim'])
    try:
        return validate(PlantSimConfig, section_parameters(document, 'plant_sim'), 'plant_sim.')
    except ParameterError as err:
        raise ParameterError(f'{path}: {err}') from None
