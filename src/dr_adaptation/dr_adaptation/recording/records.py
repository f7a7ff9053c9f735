"""An offline run as an experiment bag: the statuses and messages the node graph publishes."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import yaml
from dr_common.stamps import stamp_of_sample
from dr_common.topics import ACTUATION_TYPE, CLOCK_TYPE, DISPLACEMENT_TYPE, STATUS_TYPE

from ..messages import decision_to_status, start_status
from ..supervisor import State, Supervisor
from .provenance import software_version, write_provenance
from .typestore import TOPICS, stamp_ns, typestore
from .writer import BagWriter

if TYPE_CHECKING:
    from ..runner import RunRecord
    from ..scenario import Scenario
    from ..supervisor import Decision


def _namespace_status() -> SimpleNamespace:
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0),
                                                  frame_id=''))


def _status_message(status: SimpleNamespace) -> Any:
    store = typestore()
    header_type = store.types['std_msgs/msg/Header']
    time_type = store.types['builtin_interfaces/msg/Time']
    fields = dict(vars(status))
    stamp = status.header.stamp
    fields['header'] = header_type(stamp=time_type(sec=stamp.sec, nanosec=stamp.nanosec),
                                   frame_id=status.header.frame_id)
    # rosidl's defaults, for the fields a START status leaves unset.
    defaults = {'step': 0, 'reason': '', 'sample': 0, 'pair_changed': False, 'k_hat': 0.0,
                'c_hat': 0.0, 'gain': 0.0, 'delay': 0.0, 'frequency_hz': 0.0}
    for name, value in defaults.items():
        fields.setdefault(name, value)
    return store.types[STATUS_TYPE](**fields)


def status_messages(decisions: Iterable[Decision], sample_rate_hz: float, *,
                    start_fields: Mapping[str, Any] | None = None) -> list[Any]:
    """Rosbags ``AdaptationStatus`` objects: a START status, then one per decision.

    ``start_fields`` are those the supervisor node sets in its START status
    (``next_event_sample``, ``k_hat``, ``c_hat``, ``frequency_hz``).
    """
    fields = dict(start_fields or {})
    next_event = int(fields.pop('next_event_sample', 0))
    messages = [_status_message(start_status(next_event, State.PASSIVE, 'supervisor started',
                                             _namespace_status, **fields))]
    messages += [_status_message(decision_to_status(d, sample_rate_hz, _namespace_status))
                 for d in decisions]
    return messages


def write_run_record(path: str | Path, record: RunRecord, scenario: Scenario, *,
                     scenario_text: str | None = None, storage: str = 'mcap',
                     overwrite: bool = False, frame_id: str = '') -> Path:
    """Write an offline run (:func:`dr_adaptation.runner.run_scenario`) as an experiment bag.

    The bag has what the node graph publishes: every ``DisplacementSample`` and
    ``ActuationCommand`` stamped t_k = k / f_s, a START status and one
    ``AdaptationStatus`` per decision (stamped at its sample), and ``/clock`` every
    ``plant_sim.lockstep.clock_every`` samples. ``saturated`` and ``enabled`` of the
    commands are reconstructed (|u| at the force limit; the decisions' ``enabled``).
    """
    store = typestore()
    types = store.types
    time_type, header_type = types['builtin_interfaces/msg/Time'], types['std_msgs/msg/Header']
    fs = record.sample_rate_hz
    writer = BagWriter(path, list(TOPICS.values()), storage=storage, overwrite=overwrite,
                       merge=True, custom_data={'dr.software_version': software_version(),
                                                'dr.tool': 'write_run_record'})
    if scenario_text is None:
        scenario_text = yaml.safe_dump(scenario.document, sort_keys=False)
    write_provenance(writer.path, scenario_text=scenario_text, tool='write_run_record',
                     extra={'scenario_source': scenario.source})

    def header(k: int) -> Any:
        sec, nanosec = stamp_of_sample(k, fs)
        return header_type(stamp=time_type(sec=sec, nanosec=nanosec), frame_id=frame_id)

    fresh = Supervisor(scenario.supervisor)
    statuses = status_messages(record.decisions, fs, start_fields={
        'next_event_sample': fresh.next_event_sample, 'k_hat': fresh.k_hat,
        'c_hat': fresh.c_hat, 'frequency_hz': fresh.frequency_hz})
    writer.write('/adaptation_status', 0, store.serialize_cdr(statuses[0], STATUS_TYPE))
    by_sample: dict[int, list[Any]] = {}
    for status in statuses[1:]:
        by_sample.setdefault(int(status.sample), []).append(status)
    limit = scenario.controller.max_force
    clock_every = scenario.plant.lockstep.clock_every
    enabled = scenario.controller.enabled
    pending = sorted(record.decisions, key=lambda d: d.sample)
    index = 0
    for k in range(record.time.size):
        stamp = stamp_ns(header(k).stamp)
        if clock_every and k % clock_every == 0:
            clock = types[CLOCK_TYPE](clock=header(k).stamp)
            writer.write('/clock', stamp, store.serialize_cdr(clock, CLOCK_TYPE))
        sample = types[DISPLACEMENT_TYPE](header=header(k), sample=k, x_p=float(record.x_p[k]),
                                          x_a=float(record.x_a[k]),
                                          excitation=float(record.excitation[k]))
        writer.write('/displacements', stamp, store.serialize_cdr(sample, DISPLACEMENT_TYPE))
        while index < len(pending) and pending[index].sample < k:
            if pending[index].pair_changed:
                enabled = pending[index].enabled
            index += 1
        u = float(record.u[k])
        command = types[ACTUATION_TYPE](
            header=header(k), sample=k, u=u, gain=float(record.gain[k]),
            delay=float(record.delay[k]), saturated=bool(limit > 0 and abs(u) >= limit),
            enabled=bool(enabled))
        writer.write('/actuation', stamp, store.serialize_cdr(command, ACTUATION_TYPE))
        for status in by_sample.get(k, ()):
            writer.write('/adaptation_status', stamp, store.serialize_cdr(status, STATUS_TYPE))
        if k % 2000 == 1999:
            writer.split()
    writer.close()
    return writer.path
