"""The bag core (dr_adaptation.bag): writing, the rosbag2 v9 layout, reading, bad bags.

No ROS needed: bags are written from the offline runner's record and read with rosbags.
The round trip through the recorder node is in test_recorder.py.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from dr_adaptation.bag import BagError, BagWriter, read_run, write_run_record
from dr_adaptation.replay import differing_fields
from dr_adaptation.runner import run_scenario
from dr_common import topics
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from dr_adaptation import bag

HERE = Path(__file__).resolve().parent
VENV = Path(sys.prefix)


def _load(name: str):  # noqa: ANN202
    spec = importlib.util.spec_from_file_location(name, HERE / f'{name}.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


publisher = _load('bag_publisher')


@pytest.fixture(scope='module')
def offline():  # noqa: ANN201
    """Run the test scenario for 4 s (a correction step included)."""
    scenario = publisher.scenario(4.0)
    return scenario, run_scenario(scenario)


@pytest.fixture(scope='module', params=['mcap', 'sqlite3'])
def written(request, offline, tmp_path_factory):  # noqa: ANN001, ANN201
    scenario, record = offline
    path = tmp_path_factory.mktemp(request.param) / 'run'
    write_run_record(path, record, scenario, storage=request.param)
    return path, scenario, record


# ----------------------------------------------------------------------------- types
def test_the_core_imports_no_rclpy() -> None:
    code = ("import sys; sys.modules['rclpy'] = None; sys.modules['dr_interfaces'] = None\n"
            'import dr_adaptation.bag, dr_adaptation.replay, dr_adaptation.cli.replay\n'
            'import dr_adaptation.cli.report, dr_adaptation.cli.export\n')
    subprocess.run([sys.executable, '-c', code], check=True)


@pytest.mark.parametrize('msgtype', [*topics.DR_TYPES, topics.CLOCK_TYPE,
                                     topics.PARAMETER_EVENT_TYPE, topics.DIAGNOSTICS_TYPE])
def test_type_hash_is_the_one_rosidl_generated(msgtype: str) -> None:
    # rosidl writes each type's RIHS01 hash into share/<pkg>/msg/<Type>.json; rclpy
    # reports that one on the graph (checked live in test_recorder.py).
    package, _, name = msgtype.split('/')
    description = json.loads((VENV / 'share' / package / 'msg' / f'{name}.json').read_text())
    expected = {h['type_name']: h['hash_string'] for h in description['type_hashes']}
    assert bag.type_hash(msgtype) == expected[msgtype]


def test_leading_time_reads_the_stamp_of_any_stamped_message(offline) -> None:  # noqa: ANN001
    store = bag.typestore()
    time_type = store.types['builtin_interfaces/msg/Time']
    header = store.types['std_msgs/msg/Header'](stamp=time_type(sec=12, nanosec=345),
                                                frame_id='a frame')
    sample = store.types[bag.DISPLACEMENT_TYPE](header=header, sample=7, x_p=1.0, x_a=2.0,
                                                excitation=3.0)
    data = store.serialize_cdr(sample, bag.DISPLACEMENT_TYPE)
    assert bag.leading_time_ns(data) == 12_000_000_345
    big = store.serialize_cdr(sample, bag.DISPLACEMENT_TYPE, little_endian=False)
    assert bag.leading_time_ns(big) == 12_000_000_345
    clock = store.serialize_cdr(store.types[bag.CLOCK_TYPE](clock=time_type(sec=1, nanosec=2)),
                                bag.CLOCK_TYPE)
    assert bag.leading_time_ns(clock) == 1_000_000_002


# ----------------------------------------------------------------------------- round trip
def test_offline_bag_round_trip_keeps_every_value(written) -> None:  # noqa: ANN001
    path, scenario, record = written
    run = read_run(path)
    n = record.time.size
    assert run.counts['/displacements'] == n and run.counts['/actuation'] == n
    np.testing.assert_array_equal(run.sample, np.arange(n))
    for name in ('x_p', 'x_a', 'excitation'):
        np.testing.assert_array_equal(getattr(run, name), getattr(record, name))
    np.testing.assert_array_equal(run.time, np.arange(n) / record.sample_rate_hz)
    assert run.commands is not None
    np.testing.assert_array_equal(run.commands['u'], record.u)
    np.testing.assert_array_equal(run.commands['gain'], record.gain)
    assert len(run.decisions) == len(record.decisions)
    for got, want in zip(run.decisions, record.decisions, strict=True):
        assert differing_fields(got, want) == []
    assert int(run.statuses[0].event) == 3  # START first
    assert run.scenario is not None and run.scenario.document == scenario.document
    assert 'dr_adaptation' in run.provenance['software_version']


def test_metadata_is_rosbag2_version_9(written) -> None:  # noqa: ANN001
    path, _, record = written
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    # The keys rosbag2's yaml.hpp (Jazzy) encodes and decodes for version 9.
    assert set(info) == {'version', 'storage_identifier', 'duration', 'starting_time',
                         'message_count', 'topics_with_message_count', 'compression_format',
                         'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                         'ros_distro'}
    assert info['version'] == 9 and info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == [f['path'] for f in info['files']]
    assert all((path / p).is_file() for p in info['relative_file_paths'])
    assert info['message_count'] == sum(t['message_count']
                                        for t in info['topics_with_message_count'])
    assert info['message_count'] == sum(f['message_count'] for f in info['files'])
    assert info['duration']['nanoseconds'] == round((record.time.size - 1) * 1e6)
    by_name = {t['topic_metadata']['name']: t['topic_metadata']
               for t in info['topics_with_message_count']}
    samples = by_name['/displacements']
    assert samples['type_description_hash'] == bag.type_hash(bag.DISPLACEMENT_TYPE)
    # Version 9: a YAML sequence of profiles with the enum names (not a string).
    (profile,) = samples['offered_qos_profiles']
    assert profile['history'] == 'keep_last' and profile['depth'] == bag.SAMPLE_QOS.depth
    assert profile['reliability'] == 'reliable' and profile['durability'] == 'transient_local'
    assert by_name['/adaptation_status']['offered_qos_profiles'][0]['durability'] == \
        'transient_local'
    assert by_name['/clock']['offered_qos_profiles'][0]['reliability'] == 'best_effort'
    assert set(info['custom_data']) >= {'dr.software_version'}


def test_any_reader_reads_it_without_the_interface_package(written) -> None:  # noqa: ANN001
    path, _, record = written
    code = textwrap.dedent(f"""
        import sys
        sys.modules['dr_interfaces'] = None  # the package must not be needed
        sys.path = [p for p in sys.path if 'dr_interfaces' not in p]
        from pathlib import Path
        from rosbags.highlevel import AnyReader
        with AnyReader([Path({str(path)!r})]) as reader:  # types from the bag only
            conns = [c for c in reader.connections if c.topic == '/displacements']
            xs = [reader.deserialize(d, c.msgtype).x_p for c, _, d in reader.messages(conns)]
        print(len(xs), repr(sum(xs)), repr(xs[-1]))
    """)
    env = {k: v for k, v in os.environ.items() if k not in ('AMENT_PREFIX_PATH', 'PYTHONPATH')}
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, env=env).stdout.split()
    assert int(out[0]) == record.time.size
    assert float(out[1]) == float(sum(record.x_p.tolist()))
    assert float(out[2]) == record.x_p[-1]


# ----------------------------------------------------------------------------- splits
def _messages(count: int, start_ns: int = 0) -> list[tuple[int, bytes]]:
    store = bag.typestore()
    time_type = store.types['builtin_interfaces/msg/Time']
    out = []
    for k in range(count):
        t = start_ns + k * 1_000_000
        header = store.types['std_msgs/msg/Header'](
            stamp=time_type(sec=t // 10**9, nanosec=t % 10**9), frame_id='')
        msg = store.types[bag.DISPLACEMENT_TYPE](header=header, sample=k, x_p=k * 1e-6,
                                                 x_a=0.0, excitation=0.0)
        out.append((t, store.serialize_cdr(msg, bag.DISPLACEMENT_TYPE)))
    return out


SAMPLES_ONLY = [bag.TOPICS['displacements']]


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_every_split_is_readable_before_the_bag_is_closed(tmp_path: Path, storage: str) -> None:
    writer = BagWriter(tmp_path / 'b', SAMPLES_ONLY, storage=storage)
    for index, (t, data) in enumerate(_messages(1000)):
        writer.write('/displacements', t, data)
        if index % 300 == 299:
            assert writer.split()
    # Not closed (as after a SIGKILL): the three closed splits are a valid bag.
    assert writer.pending == 100
    with Reader(tmp_path / 'b') as reader:
        assert reader.message_count == 900
        assert len(reader.storage.storages) == 3
        samples = [d for _, _, d in reader.messages()]
    assert len(samples) == 900
    writer.close()  # merges the four files into one
    assert sorted(p.name for p in (tmp_path / 'b').iterdir()) == ['b' + writer.suffix,
                                                                  'metadata.yaml']
    with Reader(tmp_path / 'b') as reader:
        assert reader.message_count == 1000


def test_without_merge_the_closed_bag_is_multi_file(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'b', SAMPLES_ONLY, merge=False)
    for t, data in _messages(10):
        writer.write('/displacements', t, data)
        writer.split()
    writer.close()
    info = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    files = info['rosbag2_bagfile_information']['files']
    assert [f['path'] for f in files] == [f'b_{i}.mcap' for i in range(10)]
    assert [f['starting_time']['nanoseconds_since_epoch'] for f in files] == \
        [i * 1_000_000 for i in range(10)]


def test_rosbags_cannot_read_a_truncated_mcap(tmp_path: Path) -> None:
    # Why the writer closes split files: rosbags needs the MCAP footer (and summary).
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / 'w', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/clock', bag.CLOCK_TYPE, typestore=store)
        for k in range(1000):
            clock = store.types[bag.CLOCK_TYPE](
                clock=store.types['builtin_interfaces/msg/Time'](sec=k, nanosec=0))
            writer.write(connection, k, store.serialize_cdr(clock, bag.CLOCK_TYPE))
    file = tmp_path / 'w' / 'w.mcap'
    data = file.read_bytes()
    file.write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match='truncated or incomplete'):
        bag.open_reader(tmp_path / 'w')


# ----------------------------------------------------------------------------- bad targets
def test_existing_path_is_refused_and_overwrite_replaces_only_a_bag(tmp_path: Path) -> None:
    BagWriter(tmp_path / 'b', SAMPLES_ONLY).close()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'b', SAMPLES_ONLY)
    BagWriter(tmp_path / 'b', SAMPLES_ONLY, overwrite=True).close()
    (tmp_path / 'notabag').mkdir()
    (tmp_path / 'notabag' / 'precious.txt').write_text('keep me')
    with pytest.raises(BagError, match='not a bag'):
        BagWriter(tmp_path / 'notabag', SAMPLES_ONLY, overwrite=True)
    assert (tmp_path / 'notabag' / 'precious.txt').exists()


def test_unwritable_path_and_full_disk_fail_at_start(tmp_path: Path) -> None:
    (tmp_path / 'file').write_text('')
    with pytest.raises(BagError, match='cannot create the bag'):
        BagWriter(tmp_path / 'file' / 'b', SAMPLES_ONLY)
    with pytest.raises(BagError, match='MiB free'):
        BagWriter(tmp_path / 'b', SAMPLES_ONLY, min_free_bytes=2**62)
    with pytest.raises(BagError, match='storage must be'):
        BagWriter(tmp_path / 'c', SAMPLES_ONLY, storage='rosbag1')


# ----------------------------------------------------------------------------- bad bags
def test_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(BagError, match='no such bag'):
        read_run(tmp_path / 'missing')
    (tmp_path / 'b' / 'b_0').mkdir(parents=True)
    with pytest.raises(BagError, match='no metadata.yaml.*before its first flush'):
        read_run(tmp_path / 'b')


def test_bag_without_the_needed_topics(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'b', [bag.TOPICS['/clock']])
    writer.close()
    with pytest.raises(BagError, match=r'no topic displacements \(dr_interfaces/msg/'
                       r'DisplacementSample\).*it has: /clock'):
        read_run(tmp_path / 'b')
    writer = BagWriter(tmp_path / 'c', SAMPLES_ONLY)
    for t, data in _messages(5):
        writer.write('/displacements', t, data)
    writer.close()
    with pytest.raises(BagError, match='no topic adaptation_status'):
        read_run(tmp_path / 'c')
    assert read_run(tmp_path / 'c', need_statuses=False).sample.size == 5


def test_bag_of_another_message_type(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / 'b', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/displacements', 'std_msgs/msg/String',
                                           typestore=store)
        msg = store.types['std_msgs/msg/String'](data='hello')
        writer.write(connection, 1, store.serialize_cdr(msg, 'std_msgs/msg/String'))
    with pytest.raises(BagError, match='/displacements has type std_msgs/msg/String, '
                       'expected dr_interfaces/msg/DisplacementSample'):
        read_run(tmp_path / 'b')


def test_truncated_bag_file(written, tmp_path: Path) -> None:  # noqa: ANN001
    path, _, _ = written
    copy = tmp_path / 'copy'
    copy.mkdir()
    for item in path.iterdir():
        data = item.read_bytes()
        if item.suffix in ('.mcap', '.db3'):
            data = data[:len(data) // 3]
        (copy / item.name).write_bytes(data)
    with pytest.raises(BagError, match=str(copy)):
        read_run(copy)


# ----------------------------------------------------------------------------- repeats
def test_a_message_recorded_twice_identically_is_read_once(tmp_path: Path) -> None:
    # plant_sim publishes sample 0 again when no command came for it
    # (lockstep.start_retry); the recorder has both.
    messages = _messages(20)
    writer = BagWriter(tmp_path / 'b', SAMPLES_ONLY)
    writer.write('/displacements', *messages[0])
    for t, data in messages:
        writer.write('/displacements', t, data)
    writer.close()
    run = read_run(tmp_path / 'b', need_statuses=False)
    assert run.counts['/displacements'] == 21
    np.testing.assert_array_equal(run.sample, np.arange(20))
    assert bag.contiguous_samples(run) == 20


def test_a_sample_recorded_twice_with_other_values_is_an_error(tmp_path: Path) -> None:
    store = bag.typestore()
    messages = _messages(20)
    t, data = messages[5]
    other = store.deserialize_cdr(data, bag.DISPLACEMENT_TYPE)
    other.x_p = 1.0
    writer = BagWriter(tmp_path / 'b', SAMPLES_ONLY)
    for message in [*messages[:6], (t, store.serialize_cdr(other, bag.DISPLACEMENT_TYPE)),
                    *messages[6:]]:
        writer.write('/displacements', *message)
    writer.close()
    run = read_run(tmp_path / 'b', need_statuses=False)
    with pytest.raises(BagError, match='sample 5 appears more than once'):
        bag.contiguous_samples(run)
