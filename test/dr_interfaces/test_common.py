"""dr_common, the ROS-free shared definitions, against the .msg files and exact arithmetic."""

from __future__ import annotations

import re
from fractions import Fraction
from pathlib import Path

import pytest
from dr_common import messages, topics
from dr_common.stamps import stamp_of_sample

MSG_DIR = Path(__file__).resolve().parents[2] / 'src' / 'dr_interfaces' / 'msg'


def msg_constants(name: str) -> dict[str, int]:
    """Return the constants ``uint8 NAME=value`` a .msg file defines (from its text)."""
    text = (MSG_DIR / f'{name}.msg').read_text(encoding='utf-8')
    return {m[1]: int(m[2]) for m in re.finditer(r'^u?int\d+ ([A-Z_]+)=(\d+)', text, re.M)}


def test_event_constants_are_the_ones_adaptation_status_msg_defines() -> None:
    defined = {k: v for k, v in msg_constants('AdaptationStatus').items()
               if k.startswith('EVENT_')}
    ours = {k: getattr(messages, k) for k in dir(messages) if k.startswith('EVENT_')}
    assert ours == defined
    assert len(defined) == 4


def test_supervisor_states_are_the_ones_adaptation_status_msg_defines() -> None:
    from dr_adaptation.supervisor import State

    defined = {k: v for k, v in msg_constants('AdaptationStatus').items()
               if not k.startswith('EVENT_')}
    assert {s.name: int(s) for s in State} == defined


def test_every_topic_type_names_a_message_of_its_package() -> None:
    for topic in topics.TOPICS.values():
        package, kind, name = topic.msgtype.split('/')
        assert kind == 'msg' and name[0].isupper()
        if package == 'dr_interfaces':
            assert (MSG_DIR / f'{name}.msg').is_file(), topic.msgtype
    assert set(topics.DR_TYPES) == {f'dr_interfaces/msg/{p.stem}' for p in MSG_DIR.glob('*.msg')}


def test_the_loop_readers_are_volatile_and_the_observers_transient_local() -> None:
    # A node that (re)joins the loop must not act on old samples; an observer late to
    # match must still get what the writer holds (topics.py's docstring).
    assert topics.LOOP_QOS.durability is topics.Durability.VOLATILE
    for spec in (topics.SAMPLE_QOS, topics.OBSERVER_QOS, topics.STATUS_QOS,
                 topics.REALTIME_QOS):
        assert spec.durability is topics.Durability.TRANSIENT_LOCAL
        assert spec.reliability is topics.Reliability.RELIABLE
    assert topics.SAMPLE_QOS.depth == topics.LOOP_QOS.depth == 100 * 1000  # 100 s at 1 kHz


@pytest.mark.parametrize('rate', [1000.0, 3.0, 7.0, 48_000.0])
def test_stamp_of_sample_is_k_over_fs_rounded_to_the_nanosecond(rate: float) -> None:
    for k in (0, 1, 2, 999, 1000, 10**6 + 7, 3 * 10**8, 10**12 + 1):
        exact = Fraction(k) / Fraction(rate) * 10**9  # t_k in ns, exact rational
        sec, nanosec = stamp_of_sample(k, rate)
        assert 0 <= nanosec < 10**9
        assert abs(sec * 10**9 + nanosec - exact) <= Fraction(1, 2)


def test_stamp_of_sample_at_a_fractional_rate_is_within_a_nanosecond() -> None:
    rate = 999.5
    for k in (0, 1, 1999, 10**6 + 7, 3 * 10**8):
        exact = Fraction(k) / Fraction(rate) * 10**9
        sec, nanosec = stamp_of_sample(k, rate)
        assert abs(sec * 10**9 + nanosec - exact) <= 1
