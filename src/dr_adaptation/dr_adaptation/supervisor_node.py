"""The ``adaptation_supervisor`` node: the supervisor state machine on live samples.

A thin adapter around :class:`dr_adaptation.supervisor.Supervisor`. It keeps the newest
``history_length`` samples of ``displacements`` in a ring buffer, calls the supervisor
at the samples it asks for, and:

* sets the controller's ``gain``, ``delay``, ``enabled`` (and ``pair_from_sample`` =
  the decision's sample + 1) in one ``set_parameters_atomically`` call to the
  controller's parameter service, when a decision changes the pair;
* publishes every decision as ``AdaptationStatus`` on ``adaptation_status`` (after the
  controller has accepted the pair, so a lockstep controller that waits for it knows
  the parameters it has are those of the decision), and a START status when it starts;
* holds and reports it (state HOLDING) when the controller refuses a pair or does not
  answer within ``service_timeout``; a safety stop is never given up: it is reported
  NOT APPLIED, logged as a loss of control, and asked for again at the next window
  (the controller disables itself when it sees that status);
* announces every safety stop it sends on ``safety_stop_pending``
  (``dr_interfaces/SafetyStopPending``) and repeats it every 0.1 s until the controller
  confirms it: a supervisor that dies before it can report a stop NOT APPLIED leaves the
  controller that evidence, and its silence (the controller's stop watchdog);
* reaches the controller as ``controller_node`` relative to its own namespace;
* ignores the newest sample received again with the same values (a lockstep plant
  that had no command for it publishes it again); starts over when the sample number
  goes back (a restarted plant); started while an
  experiment runs (its first sample past its first event), it says so and holds;
* watches the controller's parameter events: a pair set there by hand (``ros2 param
  set``, no ``pair_from_sample``) pauses adaptation, reported as MANUAL, while the
  safety routine judges that pair; ``~/resume`` (``std_srvs/srv/Trigger``) sets the
  supervisor's own pair again and goes on with the corrections;
* feeds the supervisor the rig's missed commands: from each ``diagnostics``
  (``diagnostic_msgs/DiagnosticArray``) of ``hardware_bridge``, the samples since the
  last one (``newest_sample``) and the commands the target missed over them (the
  change of ``target_missed_samples``), so no correction step is computed from a
  window with too many (``safety.max_missed_fraction``);
* serves ``~/evaluate_pair`` (``dr_interfaces/srv/EvaluatePair``): the rightmost roots
  of (5) on the nominal plant for a candidate pair, its spectral abscissa and settling
  time (29), so a user can check a pair before setting it.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from dr_common.ros.node_runtime import run, wall_timer
from dr_common.ros.parameters import declare_model, model_defaults
from dr_common.ros.topics import (
    ADAPTATION_STATUS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    DISPLACEMENTS,
    LOOP_QOS,
    SAFETY_STOP_PENDING,
    STATUS_QOS,
    STOP_PENDING_QOS,
)
from dr_common.stamps import stamp_of_sample
from dr_common.startup_trace import mark
from dr_common.wire import decode_displacement
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterEvent, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.node import Node
from rclpy.qos import qos_profile_parameter_events
from std_srvs.srv import Trigger

from dr_interfaces.msg import AdaptationStatus, DisplacementSample, SafetyStopPending
from dr_interfaces.srv import EvaluatePair

from .config import SupervisorConfig
from .messages import decision_to_status, start_status
from .supervisor import Decision, EventKind, State, Supervisor, import_decision_modules


def _parameter(name: str, value: float | bool | int) -> ParameterMsg:
    if isinstance(value, bool):
        typed = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, int):
        typed = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    else:
        typed = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    return ParameterMsg(name=name, value=typed)


def format_decision(decision: Decision) -> str:
    """One readable line for the log."""
    text = (f'{decision.kind.value} at t = {decision.time:.3f} s (sample {decision.sample}): '
            f'{decision.state.name.lower()}: {decision.reason}')
    if decision.kind is EventKind.CORRECTION or decision.pair_changed:
        text += (f' | k^ = {decision.k_hat:.6g} N/m, c^ = {decision.c_hat:.6g} N s/m, '
                 f'g = {decision.gain:.6g} N/m, tau = {decision.delay * 1e3:.6g} ms, '
                 f'RMS(x_p) = {decision.rms_x_p:.3g} m')
    return text


#: How many recent decisions :attr:`SupervisorNode.decisions` keeps (hours of them).
DECISIONS_KEPT = 10_000

class SupervisorNode(Node):
    """The adaptation supervisor node (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('adaptation_supervisor', **kwargs)
        self.config = declare_model(self, SupervisorConfig,
                                    read_only=tuple(model_defaults(SupervisorConfig)))
        self.rate = self.config.sample_rate_hz
        #: The most recent decisions (inspection, tests); the full record is the
        #: adaptation_status topic (and the bag). Bounded: a node may run for days.
        self.decisions: deque[Decision] = deque(maxlen=DECISIONS_KEPT)
        self._status = self.create_publisher(AdaptationStatus, ADAPTATION_STATUS, STATUS_QOS)
        # Relative: resolved in this node's namespace, as the controller's node name is
        # (a graph started under -r __ns:=/rig1 reaches /rig1/dr_controller).
        service = f'{self.config.controller_node}/set_parameters_atomically'
        self._client = self.create_client(SetParametersAtomically, service)
        self.stops_not_applied = 0  #: safety stops the controller refused or left unanswered
        self._queue: deque[Decision] = deque()  # decisions waiting for a pair change's answer
        self._in_flight: tuple[Decision, float] | None = None
        #: The safety stop sent and not yet confirmed (announced every 0.1 s).
        self._pending_stop: Decision | None = None
        self._stop_pending = self.create_publisher(SafetyStopPending, SAFETY_STOP_PENDING,
                                                   STOP_PENDING_QOS)
        self._start()
        # Before the run, what its decisions import on first use (in lockstep the
        # controller waits for each decision, supervisor_timeout at most); before the
        # samples' subscription, so the plant does not start without it.
        import_decision_modules(self.config)
        self.create_subscription(DisplacementSample, DISPLACEMENTS, self._on_sample, LOOP_QOS,
                                 raw=True)
        wall_timer(self, 0.1, self._watch_request)
        self.create_service(EvaluatePair, '~/evaluate_pair', self._evaluate_pair)
        # Manual overrides: the controller's own parameter events (a pair set by hand).
        name = self.config.controller_node
        here = self.get_namespace().rstrip('/')
        self._controller_fqn = name if name.startswith('/') else f'{here}/{name}'
        self.create_subscription(ParameterEvent, '/parameter_events', self._on_parameter_event,
                                 qos_profile_parameter_events)
        self.create_service(Trigger, '~/resume', self._resume)
        #: (newest_sample, target_missed_samples) of the bridge's last diagnostics.
        self._missed_mark: tuple[int, int] | None = None
        # hardware_bridge's diagnostics (relative: the bridge of this node's namespace).
        self.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on_diagnostics,
                                 DIAGNOSTICS_QOS)

    def _start(self, reason: str = 'supervisor started') -> None:
        self.supervisor = Supervisor(self.config)
        size = self.supervisor.history_length
        self._x_p = np.zeros(size)
        self._x_a = np.zeros(size)
        self._force = np.zeros(size)  #: the excitation channel (tracking.reference)
        self._size = size
        self._newest = -1
        self._next_event = self.supervisor.next_event_sample
        self._pending_stop = None
        self._status.publish(start_status(
            self._next_event, State.PASSIVE, reason, AdaptationStatus,
            k_hat=self.supervisor.k_hat, c_hat=self.supervisor.c_hat,
            frequency_hz=self.supervisor.frequency_hz))
        self.get_logger().info(f'{reason}; first event at sample {self._next_event}')

    def _evaluate_pair(self, request: EvaluatePair.Request,
                       response: EvaluatePair.Response) -> EvaluatePair.Response:
        """Spectrum of (5) on the nominal plant for the requested (gain, delay)."""
        from .spectrum import coupled_spectrum, settling_time

        nominal = self.config.nominal
        try:
            spectrum = coupled_spectrum(nominal.primary, nominal.absorber, request.gain,
                                        request.delay)
        except ValueError as err:
            response.stable = False
            response.spectral_abscissa = response.settling_time = float('nan')
            response.message = f'cannot evaluate: {err}'
            return response
        sigma = float(spectrum.spectral_abscissa)
        response.stable = sigma < 0
        response.spectral_abscissa = sigma
        response.settling_time = settling_time(sigma, self.config.thresholds.settle_fraction)
        response.roots_re = [float(r.real) for r in spectrum.roots]
        response.roots_im = [float(r.imag) for r in spectrum.roots]
        response.message = (f'{"stable" if sigma < 0 else "UNSTABLE"} on the nominal plant: '
                            f'sigma = {sigma:.4g} 1/s')
        return response

    # ---------------------------------------------------------------- data
    def _on_sample(self, data: bytes) -> None:
        msg = decode_displacement(data)
        sample = msg.sample
        if self._newest < 0 and sample > self._next_event >= 0:
            self._joined_late(sample)
        if sample == self._newest >= 0 and self._is_newest(msg.x_p, msg.x_a, msg.excitation):
            return  # a repeat (a lockstep plant that had no command for it), not a restart
        if sample <= self._newest:
            self._queue.clear()
            self._in_flight = None
            self._start(f'sample {sample} after sample {self._newest}: the plant restarted; '
                        'supervisor started over')
        if self._newest >= 0 and sample > self._newest + self._size:
            self._queue.clear()
            self._in_flight = None
            self._start(f'sample {sample} after sample {self._newest}: more lost than the '
                        'history holds; supervisor started over')
        elif self._newest >= 0 and sample > self._newest + 1:
            # Samples lost on the way (a rig over UDP): hold the last values over the
            # gap, as the controller does, and take an event that falls in it.
            last = self._newest % self._size
            x_p, x_a = float(self._x_p[last]), float(self._x_a[last])
            force = float(self._force[last])
            for missing in range(self._newest + 1, sample):
                self._store(missing, x_p, x_a, force)
                if missing == self._next_event:
                    self._decide(missing)
        self._store(sample, msg.x_p, msg.x_a, msg.excitation)
        if sample == self._next_event:
            self._decide(sample)

    def _joined_late(self, sample: int) -> None:
        """Say so and hold when started while an experiment runs (never decide blind).

        The pair in force and where the schedule is are unknown here (the data start at
        ``sample``, past the first event), so no decision could be right: the node
        reports HOLDING with no next event, and starts over when the plant restarts.
        """
        reason = (f'joined a running experiment at sample {sample}, past the first event of '
                  f'the schedule (sample {self._next_event}): the pair in force and the '
                  'schedule are unknown here, so no decisions until the plant restarts '
                  '(holding)')
        self._next_event = -1
        self.supervisor.next_event_sample = -1
        self.get_logger().warning(reason)
        self._status.publish(start_status(
            -1, State.HOLDING, reason, AdaptationStatus, k_hat=self.supervisor.k_hat,
            c_hat=self.supervisor.c_hat, frequency_hz=self.supervisor.frequency_hz))

    def _store(self, sample: int, x_p: float, x_a: float, force: float) -> None:
        index = sample % self._size
        self._x_p[index] = x_p
        self._x_a[index] = x_a
        self._force[index] = force
        self._newest = sample

    def _is_newest(self, x_p: float, x_a: float, force: float) -> bool:
        """Tell whether these are the stored values of the newest sample."""
        index = self._newest % self._size
        return (x_p, x_a, force) == (float(self._x_p[index]), float(self._x_a[index]),
                                     float(self._force[index]))

    def _decide(self, sample: int) -> None:
        count = min(self._size, sample + 1)
        order = np.arange(sample + 1 - count, sample + 1) % self._size
        warned = len(self.supervisor.warnings)
        decision = self.supervisor.on_event(sample, self._x_p[order], self._x_a[order],
                                            self._force[order])
        for warning in self.supervisor.warnings[warned:]:
            self.get_logger().warning(warning)
        self._next_event = decision.next_event_sample
        # In order: a decision after a pair change waits until that change is answered
        # (a lockstep controller takes its horizon from the newest status).
        self._queue.append(decision)
        self._send_next()

    def _on_diagnostics(self, array: DiagnosticArray) -> None:
        """Note the commands the rig missed since the bridge's previous diagnostics."""
        for status in array.status:
            values = {kv.key: kv.value for kv in status.values}
            try:
                newest = int(values['newest_sample'])
                missed = int(values['target_missed_samples'])
            except (KeyError, ValueError):
                continue  # not a hardware_bridge status
            mark = self._missed_mark
            if mark is not None and newest < mark[0]:
                mark = None  # the bridge started over: its counters too
            if mark is None:
                self._missed_mark = (newest, missed)
                if newest >= 0:  # the counts so far, over the samples so far
                    self._note_missed(0, newest, missed)
                return
            self._missed_mark = (newest, missed)
            if newest > mark[0]:
                self._note_missed(mark[0] + 1, newest, missed - mark[1])
            return

    def _note_missed(self, first: int, last: int, missed: int) -> None:
        try:
            self.supervisor.note_missed_commands(first, last, missed)
        except ValueError as err:
            self.get_logger().warning(f'diagnostics of the rig not used: {err}')

    # ---------------------------------------------------------------- manual control
    def _on_parameter_event(self, event: ParameterEvent) -> None:
        """Pause adaptation (MANUAL) for a pair set on the controller by someone else.

        The supervisor's own sets (and the controller's own, a restart or a stop it
        applies itself) always carry ``pair_from_sample``; a set without it that changes
        ``gain``, ``delay`` or ``enabled`` was made by hand (``ros2 param set``).
        """
        if event.node != self._controller_fqn or self._newest < 0:
            return
        values = {p.name: p.value for p in (*event.new_parameters, *event.changed_parameters)}
        if 'pair_from_sample' in values or not values.keys() & {'gain', 'delay', 'enabled'}:
            return
        sup = self.supervisor
        gain = values['gain'].double_value if 'gain' in values else sup.gain
        delay = values['delay'].double_value if 'delay' in values else sup.delay
        enabled = values['enabled'].bool_value if 'enabled' in values else sup.enabled
        if (gain, delay, enabled) == (sup.gain, sup.delay, sup.enabled):
            return
        # Decisions not yet applied are moot: the user took over (a request in flight
        # may still land after this set: its answer is then ignored here).
        self._queue.clear()
        self._in_flight = None
        decision = sup.manual_pair(self._newest, gain, delay, enabled)
        self._next_event = decision.next_event_sample
        self.get_logger().warning(format_decision(decision))
        self._report(decision, log=False)

    def _resume(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """``~/resume``: end a manual override; the supervisor's pair is set again."""
        try:
            decision = self.supervisor.resume(max(self._newest, 0))
        except ValueError as err:
            response.success, response.message = False, f'cannot resume: {err}'
            return response
        self._next_event = decision.next_event_sample
        self._queue.append(decision)
        self._send_next()
        response.success = True
        response.message = (f'resumed at sample {decision.sample}: g = {decision.gain:.6g} N/m, '
                            f'tau = {decision.delay * 1e3:.6g} ms')
        return response

    # ---------------------------------------------------------------- the controller
    def _send_next(self) -> None:
        while self._in_flight is None and self._queue and not self._queue[0].pair_changed:
            self._report(self._queue.popleft())
        if self._in_flight is not None or not self._queue:
            return
        decision = self._queue.popleft()
        request = SetParametersAtomically.Request()
        request.parameters = [
            _parameter('gain', decision.gain), _parameter('delay', decision.delay),
            _parameter('enabled', decision.enabled),
            _parameter('pair_from_sample', int(decision.sample) + 1)]
        self._in_flight = (decision, time.monotonic())
        if decision.state is State.SAFETY_STOP and not decision.enabled:
            self._pending_stop = decision
            self._announce_stop()
        future = self._client.call_async(request)
        future.add_done_callback(lambda done, d=decision: self._on_response(d, done))

    def _on_response(self, decision: Decision, future: object) -> None:
        if self._in_flight is None or self._in_flight[0] is not decision:
            return  # answered after a timeout or a restart
        self._in_flight = None
        try:
            result = future.result().result  # type: ignore[attr-defined]
            accepted, why = result.successful, result.reason
        except Exception as err:  # noqa: BLE001 -- any failure of the call is a refusal
            accepted, why = False, f'call failed: {err}'
        if accepted:
            if decision.enabled or decision is self._pending_stop:
                self._pending_stop = None  # confirmed, or the DR is on again by decision
            self._report(decision)
        else:
            self._refused(decision, f'the controller refused it: {why}')
        self._send_next()

    def _announce_stop(self) -> None:
        """Tell the controller a stop is pending (its stop watchdog's evidence)."""
        stop = self._pending_stop
        if stop is None:
            return
        msg = SafetyStopPending()
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_of_sample(stop.sample, self.rate)
        msg.sample = int(stop.sample)
        msg.reason = stop.reason
        self._stop_pending.publish(msg)

    def _watch_request(self) -> None:
        self._announce_stop()
        if self._in_flight is None:
            return
        decision, sent = self._in_flight
        if time.monotonic() - sent > self.config.service_timeout:
            self._in_flight = None
            ready = self._client.service_is_ready()
            self._refused(decision, f'no answer from {self.config.controller_node} within '
                          f'{self.config.service_timeout:g} s (service ready: {ready})')
            self._send_next()

    def _refused(self, decision: Decision, why: str) -> None:
        try:
            held = self.supervisor.refuse(decision, why, not_before=self._newest + 1)
        except ValueError:
            # Later decisions were taken meanwhile (realtime): they stand; say so.
            self.get_logger().error(f'pair of sample {decision.sample} not applied ({why}); '
                                    'later decisions were already taken')
            return
        if held.state is State.SAFETY_STOP:
            self.stops_not_applied += 1
            self.get_logger().error(
                f'LOSS OF CONTROL: the safety stop of sample {decision.sample} was not '
                f'applied by {self._client.srv_name} ({why}); the DR may still be on. '
                f'Asking again at sample {held.next_event_sample} (the controller also '
                'disables itself when it sees this status)')
        self.get_logger().error(format_decision(held))
        self._next_event = self.supervisor.next_event_sample  # a refused stop: asked again
        self._report(held, log=False)

    def _report(self, decision: Decision, *, log: bool = True) -> None:
        self.decisions.append(decision)
        self._status.publish(decision_to_status(decision, self.rate, AdaptationStatus))
        if log and (decision.kind is not EventKind.MONITOR or decision.pair_changed
                    or decision.state is State.SAFETY_STOP):
            self.get_logger().info(format_decision(decision))


def check_scenario_files(args: Sequence[str]) -> str:
    """Return why a ``--params-file`` that is a whole scenario fails its checks ('' if none).

    A file with sections for all three nodes is a scenario: the supervisor, the one node
    that knows all three models, checks it as the offline tools do (one sample rate,
    the controller's supervisor timeout below the plant's command timeout, a delay
    buffer that holds every tuned delay), so a node graph started by hand refuses what
    ``dr-simulate`` refuses. A file for this node alone is left to the node's own model.
    """
    from dr_common.parameters import ParameterError, read_parameter_file
    from dr_common.ros.node_runtime import parameter_files

    from .scenario import NODES, ScenarioError, scenario_from_document

    for path in parameter_files(args):
        try:
            document = read_parameter_file(path)
        except ParameterError:
            continue  # rcl says it in its own words
        if not set(NODES) <= {key.rsplit('/', 1)[-1] for key in document}:
            continue
        try:
            scenario_from_document(document, path)
        except ScenarioError as err:
            return str(err)
    return ''


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dr_adaptation adaptation_supervisor``."""
    mark('adaptation_supervisor', 'imports done')
    problem = check_scenario_files(sys.argv if args is None else args)
    if problem:
        print(f'error: {problem}', file=sys.stderr, flush=True)
        return 2
    return run(SupervisorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
