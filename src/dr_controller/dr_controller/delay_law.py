"""The delayed-resonator feedback law u = g x_a(t - tau) (eq. 2): the public names.

The code lives in one module per concern: :mod:`.feedback_law` (the law, saturation,
the pair rule, the errors), :mod:`.delay_buffer` (:class:`DelayBuffer`,
:class:`BatchDelayBuffer`), :mod:`.batch_law` (:func:`batch_command`) and
:mod:`.feedback_controller` (:class:`DelayedFeedbackController`, :class:`Command`).
This module re-exports them under the old name (no ROS imports).
"""

from __future__ import annotations

from .batch_law import batch_command
from .delay_buffer import BatchDelayBuffer, DelayBuffer
from .feedback_controller import Command, DelayedFeedbackController
from .feedback_law import (
    DelayBufferError,
    DelayLawError,
    FloatArray,
    InvalidPairError,
    SampleOrderError,
    Value,
    check_pair,
    delayed_feedback,
    interpolate_delayed,
    saturate,
    split_delay,
)

__all__ = [
    'BatchDelayBuffer', 'Command', 'DelayBuffer', 'DelayBufferError', 'DelayLawError',
    'DelayedFeedbackController', 'FloatArray', 'InvalidPairError', 'SampleOrderError',
    'Value', 'batch_command', 'check_pair', 'delayed_feedback', 'interpolate_delayed',
    'saturate', 'split_delay',
]
