"""The experiment monitor: a node that keeps what goes over the graph's topics.

It subscribes to ``displacements``, ``actuation`` and ``adaptation_status``, stores
every sample, command and decision by sample number, reports progress about once a
second, and turns it all into a :class:`~dr_adaptation.runner.RunRecord`, the same
record the offline runner makes, so both give the same summary.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from dr_common.ros.topics import (
    ACTUATION,
    ADAPTATION_STATUS,
    DISPLACEMENTS,
    OBSERVER_QOS,
    STATUS_QOS,
)
from dr_common.startup_trace import mark
from dr_common.wire import decode_actuation, decode_displacement
from rclpy.node import Node

from dr_interfaces.msg import ActuationCommand, AdaptationStatus, DisplacementSample

from .messages import status_to_decision
from .runner import RunRecord
from .scenario import Scenario
from .summary import summary_window, window_rms
from .supervisor import Decision


class ExperimentMonitor(Node):
    """Listens to every topic of the graph and records it (see the module docstring)."""

    #: (exit code, message), set by :func:`dr_common.ros.node_runtime.request_exit`
    #: (there is no such attribute before: the run has not ended).
    exit_request: tuple[int, str]

    def __init__(self, scenario: Scenario, progress: Callable[[Any], None] | None = None,
                 **kwargs: Any) -> None:
        super().__init__('experiment_monitor', **kwargs)
        plant = scenario.plant
        self.rate = plant.sample_rate_hz
        self.n_samples = plant.n_samples
        n = self.n_samples
        self._x_p, self._x_a, self._excitation = np.zeros(n), np.zeros(n), np.zeros(n)
        self._u, self._gain, self._delay = np.zeros(n), np.zeros(n), np.zeros(n)
        self._have_sample = np.zeros(n, dtype=bool)
        self._have_command = np.zeros(n, dtype=bool)
        self.samples_received = 0
        self.commands_received = 0
        self.decisions: list[Decision] = []
        self._newest = -1
        self._first_wall: float | None = None
        self._last_wall: float | None = None
        self._last_message = time.monotonic()
        self._progress = progress
        frequency = scenario.supervisor.nominal.frequency_hz or plant.excitation.frequency_hz
        self._window = summary_window(self.rate, frequency)
        # Observer QoS (transient local): whatever the writers already sent before they
        # matched this node arrives too, so it cannot miss the first commands or statuses
        # (the reader-first race: dr_common.ros.topics).
        self.create_subscription(ActuationCommand, ACTUATION, self._on_command, OBSERVER_QOS,
                                 raw=True)
        self.create_subscription(AdaptationStatus, ADAPTATION_STATUS, self._on_status,
                                 STATUS_QOS)
        self.create_subscription(DisplacementSample, DISPLACEMENTS, self._on_sample,
                                 OBSERVER_QOS, raw=True)
        if progress is not None:
            self.create_timer(1.0, self._report)

    def _on_sample(self, data: bytes) -> None:
        msg = decode_displacement(data)
        k = msg.sample
        now = time.monotonic()
        self._last_message = now
        if k >= self.n_samples:
            return
        if self._first_wall is None:
            self._first_wall = now
            mark('dr-experiment', 'first sample', now)
        self._last_wall = now
        if not self._have_sample[k]:
            self.samples_received += 1
            self._have_sample[k] = True
        self._x_p[k], self._x_a[k], self._excitation[k] = msg.x_p, msg.x_a, msg.excitation
        self._newest = max(self._newest, k)

    def _on_command(self, data: bytes) -> None:
        msg = decode_actuation(data)
        k = msg.sample
        self._last_message = time.monotonic()
        if k >= self.n_samples or self._have_command[k]:
            return  # a watchdog's zero after the end, or a repeat
        self.commands_received += 1
        self._have_command[k] = True
        self._u[k], self._gain[k], self._delay[k] = msg.u, msg.gain, msg.delay

    def _on_status(self, msg: AdaptationStatus) -> None:
        self._last_message = time.monotonic()
        decision = status_to_decision(msg, self.rate)
        if decision is not None and decision.sample < self.n_samples:
            self.decisions.append(decision)

    def _report(self) -> None:
        if self._progress is None or self._newest < 0:
            return
        last = self.decisions[-1] if self.decisions else None
        from .experiment import Progress

        self._progress(Progress(
            sample=self._newest, n_samples=self.n_samples, sim_time=self._newest / self.rate,
            wall_time=time.monotonic() - (self._first_wall or time.monotonic()),
            rms_x_p=window_rms(self._x_p, self._newest, self._window),
            step=last.step if last else 0, state=last.state.name.lower() if last else '-'))

    # ---------------------------------------------------------------- results
    def complete(self) -> bool:
        """Every sample and every command of the run has arrived."""
        return self.samples_received == self.commands_received == self.n_samples

    def quiet_for(self, seconds: float) -> bool:
        """No message for ``seconds`` (trailing decisions have arrived)."""
        return time.monotonic() - self._last_message > seconds

    def loop_time(self) -> float:
        """Wall time from the first to the last sample [s]."""
        if self._first_wall is None or self._last_wall is None:
            return math.nan
        return self._last_wall - self._first_wall

    def startup_time(self, started: float) -> float:
        """Wall time from ``started`` to the first sample [s]."""
        return math.nan if self._first_wall is None else self._first_wall - started

    def record(self) -> RunRecord:
        """Everything received, as the offline runner's record (decisions in order)."""
        decisions = sorted(self.decisions, key=lambda d: d.sample)
        time_s = np.arange(self.n_samples) / self.rate
        return RunRecord(self.rate, time_s, self._x_p.copy(), self._x_a.copy(),
                         self._excitation.copy(), self._u.copy(), self._gain.copy(),
                         self._delay.copy(), decisions)
