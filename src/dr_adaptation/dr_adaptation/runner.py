"""The offline runner: plant, controller and supervisor in one loop, no ROS.

The loop is the one the node graph runs, sample by sample: the plant is read at t_k,
the controller pushes x_a and computes u_k with the pair in force, the plant holds u_k
until t_{k+1}. When the supervisor asks for sample k it decides from the samples up to
k, and a new pair applies from sample k + 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from dr_controller.delay_law import (
    BatchDelayBuffer,
    DelayedFeedbackController,
    InvalidPairError,
    check_pair,
    delayed_feedback,
    saturate,
    split_delay,
)
from dr_plant_sim.batch import BatchSampledPlant
from dr_plant_sim.sampled import SampledPlant
from numpy.typing import NDArray

from .scenario import Scenario
from .supervisor import Decision, Supervisor

FloatArray = NDArray[np.float64]
#: Called now and then with (sample, n_samples, the latest decision or None).
Progress = Callable[[int, int, Decision | None], None]


class RunRecord(NamedTuple):
    """Everything one run produced, per sample and per decision."""

    sample_rate_hz: float
    time: FloatArray  #: t_k [s]
    x_p: FloatArray  #: measured x_p(t_k) [m]
    x_a: FloatArray  #: measured x_a(t_k) [m]
    excitation: FloatArray  #: f(t_k) [N]
    u: FloatArray  #: commanded u_k [N]
    gain: FloatArray  #: g in force at sample k [N/m]
    delay: FloatArray  #: tau in force at sample k [s]
    decisions: list[Decision]


def run_scenario(scenario: Scenario, progress: Progress | None = None,
                 progress_every: int = 1000) -> RunRecord:
    """Run one scenario's schedule (passive, nominal DR, corrections) to its end.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario.
    progress : callable, optional
        Called every ``progress_every`` samples with (sample, n_samples, last decision).
    """
    plant = SampledPlant(scenario.plant)
    controller = DelayedFeedbackController(
        scenario.controller.sample_rate_hz, scenario.controller.max_delay,
        scenario.controller.max_force)
    controller.set_pair(scenario.controller.gain, scenario.controller.delay)
    controller.enabled = scenario.controller.enabled
    supervisor = Supervisor(scenario.supervisor)
    n = plant.n_samples
    x_p, x_a, force, u, gain, delay = (np.empty(n) for _ in range(6))
    decisions: list[Decision] = []
    next_event = supervisor.next_event_sample
    last: Decision | None = None
    for k in range(n):
        sample = plant.read()
        x_p[k], x_a[k], force[k] = sample.x_p, sample.x_a, sample.excitation
        controller.push(k, sample.x_a)
        if k == next_event:
            start = max(0, k + 1 - supervisor.history_length)
            last = supervisor.on_event(k, x_p[start:k + 1], x_a[start:k + 1])
            if last.pair_changed:
                try:
                    controller.set_pair(last.gain, last.delay, from_sample=k + 1,
                                        enabled=last.enabled)
                except InvalidPairError as err:  # as dr_controller refuses it: hold
                    last = supervisor.refuse(last, str(err))
            decisions.append(last)
            next_event = last.next_event_sample
        command = controller.command(k)
        u[k], gain[k], delay[k] = command.u, command.gain, command.delay
        plant.write(command.u)
        if progress is not None and k % progress_every == 0:
            progress(k, n, last)
    time = np.arange(n) / plant.sample_rate_hz
    return RunRecord(scenario.plant.sample_rate_hz, time, x_p, x_a, force, u, gain, delay,
                     decisions)


class BatchRecord(NamedTuple):
    """Measured x_p of many scenarios [m], shape (S, n), and each one's decisions."""

    sample_rate_hz: float
    x_p: FloatArray
    x_a: FloatArray
    decisions: list[list[Decision]]


def run_batch(scenarios: Sequence[Scenario], block: int = 256) -> BatchRecord:
    """Run many scenarios at once, vectorised over scenarios.

    The plant and the controller law advance all scenarios with a few array operations
    per sample; each scenario's supervisor is called only at its own events, with the
    same windows as :func:`run_scenario`. All scenarios must share the sample rate, the
    duration and the plant's number of DOFs.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The scenarios (S of them).
    block : int
        Samples gathered time-major before they are stored per scenario (speed only:
        writing one sample of S scenarios into (S, n) arrays touches S pages).
    """
    if not scenarios:
        msg = 'run_batch needs at least one scenario'
        raise ValueError(msg)
    plant = BatchSampledPlant([s.plant for s in scenarios])
    count, n = len(scenarios), plant.n_samples
    fs = plant.sample_rate_hz
    supervisors = [Supervisor(s.supervisor) for s in scenarios]
    x_p = np.zeros((count, n))
    x_a = np.zeros((count, n))
    gain = np.array([s.controller.gain for s in scenarios], dtype=float)
    delay = np.array([s.controller.delay for s in scenarios], dtype=float)
    enabled = np.array([s.controller.enabled for s in scenarios], dtype=bool)
    max_force = np.array([s.controller.max_force for s in scenarios], dtype=float)
    max_delays = [s.controller.max_delay for s in scenarios]
    capacity = max(2, max(math.floor(s.controller.max_delay * fs) + 2 for s in scenarios))
    buffer = BatchDelayBuffer(capacity, count)
    next_events = np.array([s.next_event_sample for s in supervisors])
    next_due = int(next_events.min())
    decisions: list[list[Decision]] = [[] for _ in scenarios]
    pending_p = np.zeros((block, count))
    pending_a = np.zeros((block, count))
    first = 0  # the first sample not yet stored per scenario

    def store(upto: int) -> None:
        nonlocal first
        if upto > first:
            x_p[:, first:upto] = pending_p[:upto - first].T
            x_a[:, first:upto] = pending_a[:upto - first].T
            first = upto

    def split() -> tuple[int | np.ndarray, np.ndarray, np.ndarray]:
        """The delays in whole samples and fractions, and where u is not zero."""
        whole, alpha = split_delay(delay * fs)
        common = int(whole[0]) if whole.min() == whole.max() else whole
        return common, alpha, enabled & (gain != 0.0)  # as DelayedFeedbackController

    whole, alpha, active = split()
    limited = bool(max_force.any())
    for k in range(n):
        sample = plant.read()
        pending_p[k - first] = sample.x_p
        pending_a[k - first] = sample.x_a
        buffer.push(k, sample.x_a)
        u = delayed_feedback(gain, buffer.delayed_split(k, whole, alpha))
        if limited:
            u, _ = saturate(u, max_force)
        u = np.where(active, u, 0.0)
        if k == next_due:
            store(k + 1)
            due = np.flatnonzero(next_events == k)  # their new pairs apply from k + 1
            for i in due:
                sup = supervisors[i]
                start = max(0, k + 1 - sup.history_length)
                decision = sup.on_event(k, x_p[i, start:k + 1], x_a[i, start:k + 1])
                if decision.pair_changed:
                    try:  # each scenario's own controller limits, as run_scenario
                        check_pair(decision.gain, decision.delay, max_delays[i])
                    except InvalidPairError as err:
                        decision = sup.refuse(decision, str(err))
                if decision.pair_changed:
                    gain[i], delay[i] = decision.gain, decision.delay
                    enabled[i] = decision.enabled
                decisions[i].append(decision)
                next_events[i] = decision.next_event_sample
            whole, alpha, active = split()
            waiting = next_events[next_events >= 0]
            next_due = int(waiting.min()) if waiting.size else -1
        elif k + 1 - first == block:
            store(k + 1)
        plant.write(u)
    store(n)
    return BatchRecord(fs, x_p, x_a, decisions)
