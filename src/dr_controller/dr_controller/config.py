"""Validated configuration of the delayed-feedback controller (``dr_controller`` node)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class ControllerConfig(BaseModel):
    """Parameters of the controller u = g x_a(t - tau) (eq. 2).

    ``gain`` [N/m] and ``delay`` [s] are the pair in force at start (the supervisor
    changes them at run time); ``max_force`` [N] saturates the command (0 = no limit);
    ``max_delay`` [s] sizes the delay buffer; ``watchdog_timeout`` [s] of wall time
    without a sample makes the node output zero.
    """

    model_config = ConfigDict(frozen=True, extra='forbid')

    #: g [N/m] of u = g x_a(t - tau) (eq. 2) in force at start; the supervisor sets it
    #: with (8) and the corrections.
    gain: Annotated[float, Field(ge=-1.0e7, le=1.0e7, allow_inf_nan=False)] = 0.0
    #: tau [s] of u = g x_a(t - tau) (eq. 2) in force at start; at most max_delay.
    delay: NonNegative = 0.0
    #: false: the output is u = 0 (a passive absorber); the supervisor clears it on a
    #: safety stop.
    enabled: bool = True
    #: Commands are clipped to +-max_force [N]; 0 = no limit.
    max_force: NonNegative = 0.0
    #: Largest delay tau accepted [s]; sizes the delay buffer (floor(max_delay f_s) + 2
    #: samples).
    max_delay: Annotated[float, Field(gt=0.0, le=60.0, allow_inf_nan=False)] = 1.0
    #: f_s [Hz] of the displacement samples: tau spans tau f_s samples; the same
    #: in every node of a scenario.
    sample_rate_hz: Annotated[float, Field(gt=0.0, le=1.0e6, allow_inf_nan=False)] = 1000.0
    #: Realtime: wall time without a sample after which the node commands u = 0 [s].
    watchdog_timeout: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 0.5
    #: Lockstep: compute commands ahead (tau spans many samples) and wait, at each
    #: supervisor event, for its decision, so that runs are deterministic.
    lockstep: bool = False
    #: [s] Lockstep: a supervisor silent this long is given up (the last pair is kept).
    #: Any mode: a safety stop the supervisor announced and then went silent this long
    #: without confirming disables the output here (the stop watchdog).
    supervisor_timeout: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 3.0
    #: The sample from which a (gain, delay) set together with it applies; -1 = the next.
    pair_from_sample: Annotated[int, Field(ge=-1)] = -1
    #: Samples with |x_a| above this [m], or a non-finite x_p or x_a, are rejected; the
    #: last valid x_a is held in their place.
    max_abs_displacement: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1.0
    #: The run's last sample, when known (dr-experiment sets it from the plant's duration):
    #: no command is sent for a later one (the look-ahead would otherwise answer samples
    #: that never come); -1 = open-ended.
    last_sample: Annotated[int, Field(ge=-1)] = -1

    @model_validator(mode='after')
    def _delay_fits_buffer(self) -> ControllerConfig:
        if not self.delay <= self.max_delay:
            msg = f'delay must be at most max_delay = {self.max_delay} s (got {self.delay})'
            raise ValueError(msg)
        return self
