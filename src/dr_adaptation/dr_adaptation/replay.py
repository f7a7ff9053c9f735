"""Re-running the supervisor on recorded samples and comparing with the recorded decisions.

The supervisor is driven exactly as the node and the offline runner drive it: at each
of its event samples k it gets the newest ``min(history_length, k + 1)`` samples ending
at k (``history_length`` read before the call). With the recorded scenario the replay
reproduces every recorded decision bit for bit; with overrides it says what the
supervisor would have decided. Once a replayed decision puts a different pair in force
than the recorded one, the recorded data after it were produced under another pair, so
later replayed decisions are indicative only (:attr:`ReplayResult.pair_divergence`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .config import SupervisorConfig
from .supervisor import Decision, Supervisor

#: The fields compared, in the order the table shows them.
COMPARED = ('kind', 'state', 'step', 'k_hat', 'c_hat', 'dk', 'dc', 'gain', 'delay',
            'enabled', 'pair_changed', 'g_measured', 'rms_x_p', 'rms_x_a', 'frequency_hz',
            'next_event_sample', 'reason')

DIVERGENCE_NOTE = ('the data after this point were recorded under a different pair; '
                   'later decisions are indicative only')


def _bits(value: float) -> bytes:
    return b'nan' if math.isnan(value) else struct.pack('<d', value)


def same_value(a: Any, b: Any) -> bool:
    """Bit-for-bit equality of two field values (every NaN equals every NaN)."""
    if isinstance(a, complex) or isinstance(b, complex):
        a, b = complex(a), complex(b)
        return same_value(a.real, b.real) and same_value(a.imag, b.imag)
    if isinstance(a, float) or isinstance(b, float):
        return _bits(float(a)) == _bits(float(b))
    return bool(a == b)


def differing_fields(a: Decision, b: Decision) -> list[str]:
    """Return the :data:`COMPARED` fields in which two decisions differ."""
    return [name for name in COMPARED if not same_value(getattr(a, name), getattr(b, name))]


def replay_decisions(config: SupervisorConfig, x_p: ArrayLike, x_a: ArrayLike,
                     excitation: ArrayLike | None = None) -> list[Decision]:
    """Every decision a fresh supervisor takes on samples 0 .. n - 1 of x_p, x_a [m].

    ``excitation`` [N], the samples' excitation channel, is what frequency tracking
    may read (``tracking.reference``); without it tracking reads x_a.
    """
    xp = np.asarray(x_p, dtype=float)
    xa = np.asarray(x_a, dtype=float)
    force = None if excitation is None else np.asarray(excitation, dtype=float)
    supervisor = Supervisor(config)
    decisions = []
    k = supervisor.next_event_sample
    while 0 <= k < xp.size:
        start = max(0, k + 1 - supervisor.history_length)
        decision = supervisor.on_event(k, xp[start:k + 1], xa[start:k + 1],
                                       None if force is None else force[start:k + 1])
        decisions.append(decision)
        k = decision.next_event_sample
    return decisions


class Row(NamedTuple):
    """One event sample of the comparison."""

    sample: int
    recorded: Decision | None
    replayed: Decision | None
    differences: list[str]  #: fields that differ (['missing'] if one side has no decision)
    indicative: bool  #: after the pair divergence


class ReplayResult(NamedTuple):
    rows: list[Row]
    reproduced: bool  #: every decision identical, none missing on either side
    first_difference: int | None  #: sample of the first differing row
    pair_divergence: int | None  #: first sample after which the pairs in force differ
    notes: list[str]


def _pair(decision: Decision | None, initial: tuple[float, float, bool]) -> tuple[bytes, ...]:
    gain, delay, enabled = (initial if decision is None
                            else (decision.gain, decision.delay, decision.enabled))
    return _bits(float(gain)), _bits(float(delay)), bytes([bool(enabled)])


def compare(recorded: Sequence[Decision], replayed: Sequence[Decision], *,
            initial_pair: tuple[float, float, bool] = (0.0, 0.0, True),
            last_sample: int | None = None) -> ReplayResult:
    """Line up recorded and replayed decisions by sample and compare them.

    ``last_sample``: the newest sample the replay had; recorded decisions after it are
    left out (they could not be replayed) with a note.
    """
    notes = []
    if last_sample is not None:
        beyond = [d for d in recorded if d.sample > last_sample]
        if beyond:
            notes.append(f'{len(beyond)} recorded decision(s) after sample {last_sample}, the '
                         'last sample in the bag, are not compared')
        recorded = [d for d in recorded if d.sample <= last_sample]
    by_recorded = {d.sample: d for d in recorded}
    by_replayed = {d.sample: d for d in replayed}
    if len(by_recorded) != len(recorded):
        notes.append('several recorded decisions at one sample: only the last is compared')
    rows = []
    first_difference = divergence = None
    rec_last: Decision | None = None
    rep_last: Decision | None = None
    for sample in sorted(set(by_recorded) | set(by_replayed)):
        rec, rep = by_recorded.get(sample), by_replayed.get(sample)
        if rec is not None and rep is not None:
            differences = differing_fields(rec, rep)
        else:
            differences = ['missing']
        if differences and first_difference is None:
            first_difference = sample
        rows.append(Row(sample, rec, rep, differences, divergence is not None))
        rec_last = rec if rec is not None else rec_last
        rep_last = rep if rep is not None else rep_last
        if divergence is None and _pair(rec_last, initial_pair) != _pair(rep_last, initial_pair):
            divergence = sample
    reproduced = first_difference is None and bool(rows)
    return ReplayResult(rows, reproduced, first_difference, divergence, notes)


def decision_dict(decision: Decision) -> dict[str, Any]:
    """Convert a decision to JSON-ready values (NaN stays float NaN; write_json makes it null)."""
    out: dict[str, Any] = {}
    for name in Decision._fields:
        value = getattr(decision, name)
        if isinstance(value, complex):
            value = [value.real, value.imag]
        elif hasattr(value, 'name') and name == 'state':
            value = value.name.lower()
        elif hasattr(value, 'value') and name == 'kind':
            value = value.value
        out[name] = value
    return out
