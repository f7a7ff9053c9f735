"""Sample index -> message stamp: t_k = k / f_s as ``builtin_interfaces/Time`` (no ROS)."""

from __future__ import annotations


def stamp_of_sample(sample: int, sample_rate_hz: float) -> tuple[int, int]:
    """Return (sec, nanosec) of t_k = k / f_s.

    For a whole-number rate (1000 Hz) the nanoseconds are k 1e9 / f_s rounded half to
    even in integer arithmetic, exact for any k; for another rate they are the rounded
    float quotient (within a nanosecond up to k 1e9 / f_s ~ 4e15, i.e. 46 days at 1 kHz).
    """
    rate = int(sample_rate_hz)
    if rate == sample_rate_hz and rate > 0:
        nanoseconds, rest = divmod(sample * 1_000_000_000, rate)
        if 2 * rest > rate or (2 * rest == rate and nanoseconds % 2):
            nanoseconds += 1
    else:
        nanoseconds = round(sample * 1.0e9 / sample_rate_hz)
    return nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000
