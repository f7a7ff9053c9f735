"""Did control happen as configured? The checks that make a finished run a success.

A run can reach its last sample and still not be the experiment its scenario asked for:
the supervisor never reached the controller (a wrong namespace), a pair it decided
never showed up in the commands, or a safety stop it decided was not applied. Each of
these is found here from the run's record alone (the samples, the commands with the
pair they were computed with, and the decisions), so the graph, the offline runner
and a bag are judged the same way. ROS-free.
"""

from __future__ import annotations

import numpy as np

from .config import SupervisorConfig
from .runner import RunRecord
from .supervisor import State

#: [s] A decision announced this far before the end of the run and never seen means the
#: supervisor fell silent (died or hung); closer to the end it may only be late.
SILENCE_MARGIN_S = 2.0


def scheduled_dr_on_sample(supervisor: SupervisorConfig, n_samples: int) -> int | None:
    """Return the sample of the supervisor's switch-on (``schedule.dr_on_time``) or None.

    As :class:`~dr_adaptation.supervisor.Supervisor` schedules it: the decision at
    sample round(t_on f_s) - 1 switches the DR on from the next sample.
    """
    sample = max(0, round(supervisor.schedule.dr_on_time * supervisor.sample_rate_hz) - 1)
    return sample if sample < n_samples - 1 else None


def control_failures(record: RunRecord, dr_on_sample: int | None) -> list[str]:
    """Why ``record`` is not a run of the configured control; empty if it is one.

    Parameters
    ----------
    record : RunRecord
        The run: commands (``gain`` per sample) and the supervisor's decisions.
    dr_on_sample : int or None
        The sample at which the scenario's supervisor switches the DR on, or None if
        it does not within the run (then no pair change is required).

    Returns
    -------
    list of str
        One sentence per failure: no decision at all; no pair ever changed although
        the DR was due on; a decided pair that never reached the commands; a safety
        stop reported not applied (a loss of control, even if the controller then
        disabled itself); the supervisor silent from an event it announced more than
        :data:`SILENCE_MARGIN_S` before the end.
    """
    decisions = sorted(record.decisions, key=lambda d: d.sample)
    n = record.gain.size
    if not decisions:
        return ['no decision of the supervisor was seen']
    failures: list[str] = []
    changed = [d for d in decisions if d.pair_changed]
    if dr_on_sample is not None and dr_on_sample < n - 1 and not changed:
        last = decisions[-1]
        failures.append(
            f'the supervisor never changed the pair, although the DR was due on at sample '
            f'{dr_on_sample} (last decision at sample {last.sample}: '
            f'{last.state.name.lower()}: {last.reason})')
    for decision in changed:
        start = decision.sample + 1
        if start >= n:
            continue
        # Exactly the decided gain, from the decision's next sample (lockstep) or at
        # some later sample (a rig applies it when the request is answered).
        if not np.any(record.gain[start:] == decision.gain):
            failures.append(
                f'the pair decided at sample {decision.sample} (g = {decision.gain:.6g} N/m, '
                f'tau = {decision.delay * 1e3:.6g} ms) never reached the commands')
    for decision in decisions:
        if decision.state is State.SAFETY_STOP and decision.enabled:
            after = record.u[decision.sample + 1:]
            still_on = bool(after.size) and bool(np.any(after[-min(after.size, 100):] != 0))
            failures.append(
                f'loss of control: the safety stop at sample {decision.sample} was not '
                "applied through the controller's parameters ("
                + ('the output was still on at the end)' if still_on else
                   'the output was off at the end: the controller disabled itself)'))
            break
    last = decisions[-1]
    promised = int(last.next_event_sample)
    if 0 <= promised < n - round(SILENCE_MARGIN_S * record.sample_rate_hz):
        failures.append(
            f'the supervisor fell silent: its last decision (sample {last.sample}) announced '
            f'an event at sample {promised}, and no decision came in the '
            f'{(n - promised) / record.sample_rate_hz:.3g} s of the run left after it')
    return failures
