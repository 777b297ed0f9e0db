"""Run bags (ucika_sim.bag): rosbag2 Jazzy MCAP layout, exact CDR, crash recovery."""

import importlib.util
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import yaml

from ucika_sim.cli import bag as bag_cli
from ucika_sim import bag  # noqa: E402  (the installed modules, as users get them)

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Empty, String  # noqa: E402
from ucika_msgs.msg import Design, EpisodeOutcome, SwarmState  # noqa: E402

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2._dynamic import serialize_dynamic  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

SEP = '=' * 80


def share_file(package, name):
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory(package)) / 'msg' / name


def msg_text(package, type_):
    return share_file(package, f'{type_}.msg').read_text()


def design(k):
    return Design(amplitude_rad=0.1 * k, frequency_hz=1.0 + k, body_vertical_semi_axis_m=0.05,
                  body_horizontal_semi_axis_m=0.04 + 0.001 * k, peduncle_length_m=0.07,
                  fin_span_m=0.1, fin_half_chord_m=0.02)


def swarm_state(iteration, particles=3):
    msg = SwarmState(iteration=iteration)
    msg.header.stamp = Time(sec=iteration, nanosec=500)
    msg.header.frame_id = 'swarm'
    msg.positions = [design(k + iteration) for k in range(particles)]
    msg.objective_values = [0.5 * k for k in range(particles)]
    msg.personal_best = [design(10 + k) for k in range(particles)]
    msg.personal_best_values = [1.0 + k for k in range(particles)]
    msg.global_best = design(42)
    msg.global_best_value = 3.25
    return msg


def outcome(i):
    return EpisodeOutcome(design=design(i % 5), duration_s=10.0, objective_value=float(i),
                          status=EpisodeOutcome.STATUS_OK if i % 3 else 2,
                          message=f'episode {i}')


def pose(i):
    msg = PoseStamped()
    msg.header.stamp = Time(sec=100 + i, nanosec=7)
    msg.header.frame_id = 'map'
    msg.pose.position.x = 1.5 * i
    msg.pose.orientation.w = 1.0
    return msg


def read_all(path, **kwargs):
    return list(bag.read_bag(path, **kwargs))


def reference_joint_state_empty():
    """CDR of an all-default JointState, written out field by field (XCDR1, LE)."""
    out = bytearray(b'\x00\x01\x00\x00')        # encapsulation CDR_LE, options 0
    out += struct.pack('<iI', 0, 0)             # header.stamp sec, nanosec   (payload 0..7)
    out += struct.pack('<I', 1) + b'\x00'       # header.frame_id '' -> length 1, NUL (8..12)
    out += b'\x00' * 3                          # align to 4                   (13..15)
    out += struct.pack('<I', 0)                 # name: 0 strings             (16..19)
    out += struct.pack('<I', 0)                 # position: 0 doubles, no 8-alignment
    out += struct.pack('<I', 0)                 # velocity
    out += struct.pack('<I', 0)                 # effort
    return bytes(out)


# ----------------------------------------------------------------------------- CDR

def test_joint_state_with_empty_arrays_is_exact_cdr():
    data = bag.serialize_cdr(JointState())
    assert data == reference_joint_state_empty()
    assert len(data) == 36
    # rclpy's buffer for the same message is longer (estimated size, junk padding)
    assert len(serialize_message(JointState())) > len(data)
    assert deserialize_message(data, JointState) == JointState()


def test_cdr_alignment_after_unaligned_strings_matches_rclpy():
    msg = JointState(name=['a', 'bcd'], position=[1.0], velocity=[], effort=[2.0, -3.5])
    msg.header.frame_id = 'abcd'
    data = bag.serialize_cdr(msg)
    assert deserialize_message(data, JointState) == msg
    ref = serialize_message(msg)
    # same bytes as Fast-CDR except its padding (uninitialised there, zero here)
    payload = data[4:]
    for i, (ours, theirs) in enumerate(zip(payload, ref[4:])):
        if ours != theirs:
            assert ours == 0, f'byte {i} differs and is not padding'
    # frame_id 'abcd' ends the string at payload byte 16, so the name count is at 20
    assert struct.unpack_from('<I', payload, 20)[0] == 2


def _random_value(slot_type, rng, depth=0):
    kind = type(slot_type).__name__
    if kind == 'BasicType':
        t = slot_type.typename
        if t == 'boolean':
            return rng.random() < 0.5
        if t == 'octet':
            return bytes([rng.randrange(256)])
        if t in ('char', 'uint8'):
            return rng.randrange(256)
        if t == 'int8':
            return rng.randrange(-128, 128)
        if t.startswith('uint'):
            return rng.randrange(2 ** int(t[4:]))
        if t.startswith('int'):
            bits = int(t[3:])
            return rng.randrange(-2 ** (bits - 1), 2 ** (bits - 1))
        if t == 'float':
            return struct.unpack('<f', struct.pack('<f', rng.uniform(-1e3, 1e3)))[0]
        return rng.uniform(-1e6, 1e6)
    if kind in ('UnboundedString', 'BoundedString'):
        limit = int(getattr(slot_type, 'maximum_size', 9))
        return ''.join(rng.choice('abcxyz_/é') for _ in range(rng.randrange(min(limit, 9) + 1)))
    if kind == 'NamespacedType':
        cls = getattr(importlib.import_module('.'.join(slot_type.namespaces)), slot_type.name)
        return _random_message(cls, rng, depth + 1)
    if kind in ('Array', 'UnboundedSequence', 'BoundedSequence'):
        if kind == 'Array':
            n = int(slot_type.size)
        else:
            n = rng.randrange(0, 4 if depth < 2 else 2)
            if kind == 'BoundedSequence':
                n = min(n, int(slot_type.maximum_size))
        return [_random_value(slot_type.value_type, rng, depth + 1) for _ in range(n)]
    raise NotImplementedError(kind)


def _random_message(cls, rng, depth=0):
    msg = cls()
    for (name, _), slot_type in zip(cls.get_fields_and_field_types().items(), cls.SLOT_TYPES):
        if type(slot_type).__name__ in ('UnboundedWString', 'BoundedWString'):
            continue
        setattr(msg, name, _random_value(slot_type, rng, depth))
    if cls.__module__.startswith('builtin_interfaces.'):
        msg.sec = rng.randrange(2**31)   # mcap_ros2 reads Time/Duration.sec as uint32
    return msg


def _message_classes():
    classes = []
    for package in ('std_msgs', 'geometry_msgs', 'sensor_msgs', 'rcl_interfaces',
                    'builtin_interfaces', 'ucika_msgs'):
        module = importlib.import_module(f'{package}.msg')
        for name in sorted(dir(module)):
            cls = getattr(module, name)
            if isinstance(cls, type) and hasattr(cls, 'SLOT_TYPES'):
                classes.append(cls)
    return classes


def test_random_messages_of_every_standard_type_are_exact():
    """Our bytes deserialise in rclpy to the same message, and mcap_ros2 decodes them to
    something it re-encodes to the very same bytes."""
    rng = random.Random(1234)
    classes = _message_classes()
    assert len(classes) > 60
    factory = DecoderFactory()
    checked = 0
    for schema_id, cls in enumerate(classes, start=1):
        type_name = bag.message_type_name(cls)
        encoding, text = bag.message_definition(type_name)
        assert encoding == 'ros2msg', type_name
        encode = serialize_dynamic(type_name, text)[type_name]
        for _ in range(3):
            msg = _random_message(cls, rng)
            data = bag.serialize_cdr(msg)
            assert deserialize_message(data, cls) == msg, type_name
            from mcap.records import Schema
            schema = Schema(id=schema_id, name=type_name, encoding='ros2msg', data=text.encode())
            decoded = factory.decoder_for('cdr', schema)(data)
            assert encode(decoded) == data, type_name
            checked += 1
    assert checked == 3 * len(classes)


def test_the_basic_type_table_agrees_with_struct_array_and_numpy():
    """Every explicit-width rosidl type has one width in struct, array.array and numpy."""
    import array

    import numpy as np
    from rosidl_parser.definition import EXPLICIT_INTEGER_TYPES

    from ucika_sim.bag import cdr

    assert set(cdr._BASIC) == {*EXPLICIT_INTEGER_TYPES, 'boolean', 'octet', 'char', 'float', 'double'}
    for typename, (code, size, typecode, dtype) in cdr._BASIC.items():
        assert struct.calcsize('<' + code) == size == np.dtype(dtype).itemsize, typename
        assert typecode is None or array.array(typecode).itemsize == size, typename
        kind = 'f' if typename in ('float', 'double') else 'i' if typename.startswith('int') else 'u'
        assert np.dtype(dtype).kind == kind, typename
    assert cdr._BASIC['boolean'][2] is None  # booleans take the 0/1 coercion, never the array fast path


def test_empty_message_carries_rosidl_placeholder_byte():
    assert bag.serialize_cdr(Empty()) == b'\x00\x01\x00\x00\x00'
    assert deserialize_message(bag.serialize_cdr(Empty()), Empty) == Empty()


# ------------------------------------------------------------------- schema text

def test_schema_text_is_rosbag2s_full_text_for_swarm_state():
    encoding, text = bag.message_definition('ucika_msgs/msg/SwarmState')
    assert encoding == 'ros2msg'
    # depth-first, dependencies of each level in sorted order, each once
    expected = (msg_text('ucika_msgs', 'SwarmState')
                + f'\n{SEP}\nMSG: std_msgs/Header\n' + msg_text('std_msgs', 'Header')
                + f'\n{SEP}\nMSG: builtin_interfaces/Time\n'
                + msg_text('builtin_interfaces', 'Time')
                + f'\n{SEP}\nMSG: ucika_msgs/Design\n' + msg_text('ucika_msgs', 'Design'))
    assert text == expected
    assert text.count('MSG: ucika_msgs/Design') == 1     # used by three fields
    assert 'MSG: ucika_msgs/msg/' not in text and 'MSG: std_msgs/msg/' not in text


def test_schema_text_for_pose_stamped_orders_dependencies_like_std_set():
    _, text = bag.message_definition('geometry_msgs/msg/PoseStamped')
    names = [line[5:] for line in text.split('\n') if line.startswith('MSG: ')]
    # geometry_msgs/Pose < std_msgs/Header bytewise; Pose's own deps come right after it
    assert names == ['geometry_msgs/Pose', 'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                     'std_msgs/Header', 'builtin_interfaces/Time']
    lines = text.split('\n')
    for i, line in enumerate(lines):
        if line == SEP:
            assert lines[i - 1] == '', 'an empty line precedes each delimiter'
            assert lines[i + 1].startswith('MSG: ')
    for name in names:
        package, type_ = name.split('/')
        body = msg_text(package, type_)
        assert f'{SEP}\nMSG: {name}\n{body}' in text


def test_schema_and_channel_records_in_the_file(tmp_path):
    folder = tmp_path / 'run'
    with bag.BagWriter(folder) as writer:
        writer.write('/swarm', swarm_state(1), 1_000)
        writer.write('/episodes', outcome(1), 2_000)
    with open(folder / 'run_0.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {'ucika_msgs/msg/SwarmState', 'ucika_msgs/msg/EpisodeOutcome'}
        for name, schema in schemas.items():
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode() == bag.message_definition(name)[1]
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            type_name = summary.schemas[channel.schema_id].name
            package, _, type_ = type_name.split('/')
            hashes = yaml.safe_load(share_file(package, f'{type_}.json').read_text())
            expected_hash = [h['hash_string'] for h in hashes['type_hashes']
                             if h['type_name'] == type_name][0]
            assert expected_hash.startswith('RIHS01_')
            assert channel.metadata['topic_type_hash'] == expected_hash
            assert channel.metadata['offered_qos_profiles'] == textwrap.dedent('''\
                - history: keep_last
                  depth: 10
                  reliability: reliable
                  durability: volatile
                  deadline:
                    sec: 9223372036
                    nsec: 854775807
                  lifespan:
                    sec: 9223372036
                    nsec: 854775807
                  liveliness: automatic
                  liveliness_lease_duration:
                    sec: 9223372036
                    nsec: 854775807
                  avoid_ros_namespace_conventions: false''')
        assert len(summary.chunk_indexes) >= 1
        assert all(ci.message_index_length > 0 for ci in summary.chunk_indexes)
        metadata = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert len(metadata) == 1
        embedded = yaml.safe_load(metadata[0].metadata['serialized_metadata'])
    on_disk = yaml.safe_load((folder / 'metadata.yaml').read_text())
    assert embedded == on_disk['rosbag2_bagfile_information']


def test_qos_from_rclpy_profile_and_best_effort(tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     history=HistoryPolicy.KEEP_LAST)
    folder = tmp_path / 'q'
    with bag.BagWriter(folder) as writer:
        writer.add_topic('/latched', String, qos=qos)
        writer.write('/latched', String(data='x'), 5)
    meta = yaml.safe_load((folder / 'metadata.yaml').read_text())
    profile = meta['rosbag2_bagfile_information']['topics_with_message_count'][0][
        'topic_metadata']['offered_qos_profiles'][0]
    assert profile['history'] == 'keep_last' and profile['depth'] == 1
    assert profile['reliability'] == 'best_effort'
    assert profile['durability'] == 'transient_local'
    assert profile['deadline'] == {'sec': 0, 'nsec': 0}   # rclpy's "unspecified"


# ------------------------------------------------------------------- round trip

def test_round_trip_of_several_types_in_time_order(tmp_path):
    folder = tmp_path / 'rt'
    written = []
    with bag.BagWriter(folder, chunk_size=1500, flush_every=4) as writer:
        rng = random.Random(7)
        for i in range(40):
            t = 1_700_000_000_000_000_000 + rng.randrange(10**9)   # out of order on purpose
            choice = i % 4
            topic, msg = [('/optimiser/swarm', swarm_state(i)),
                          ('/episodes', outcome(i)),
                          ('/tail/joint', JointState()),
                          ('/fish/pose', pose(i))][choice]
            writer.write(topic, msg, t)
            written.append((t, topic, msg))
    got = read_all(folder, decode='ros')
    assert [m.time_ns for m in got] == sorted(m.time_ns for m in got)
    assert len(got) == len(written)
    by_key = {(t, topic): msg for t, topic, msg in written}
    for m in got:
        assert m.message == by_key[(m.time_ns, m.topic)]
        assert m.type_name == bag.message_type_name(by_key[(m.time_ns, m.topic)])
    # the dynamic (mcap_ros2) decoding reads nested arrays too
    swarm = [m for m in read_all(folder, topics='/optimiser/swarm')]
    assert len(swarm) == 10
    first = min(swarm, key=lambda m: m.message.iteration).message
    assert first.iteration == 0 and len(first.positions) == 3
    assert first.positions[1].frequency_hz == design(1).frequency_hz
    assert first.global_best.fin_half_chord_m == 0.02
    assert list(first.objective_values) == [0.0, 0.5, 1.0]


def test_stored_bytes_are_exact_and_reencode_identically(tmp_path):
    folder = tmp_path / 'exact'
    msgs = {'/js': JointState(), '/swarm': swarm_state(3), '/pose': pose(2),
            '/cov': PoseWithCovarianceStamped()}
    with bag.BagWriter(folder) as writer:
        for k, (topic, msg) in enumerate(msgs.items()):
            writer.write(topic, msg, 10 + k)
    raw = {m.topic: m.message for m in read_all(folder, decode='raw')}
    assert raw['/js'] == reference_joint_state_empty()
    with open(folder / 'exact_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            encode = serialize_dynamic(schema.name, schema.data.decode())[schema.name]
            assert encode(decoded) == message.data, channel.topic
            assert message.data == bag.serialize_cdr(msgs[channel.topic])


def test_plain_dict_messages_use_the_schema(tmp_path):
    folder = tmp_path / 'dict'
    with bag.BagWriter(folder) as writer:
        writer.add_topic('/design', 'ucika_msgs/msg/Design')
        writer.write('/design', {'amplitude_rad': 0.3, 'fin_span_m': 0.12}, 1)
        with pytest.raises(TypeError):
            writer.write('/design', outcome(1), 2)
    (m,) = read_all(folder, decode='ros')
    assert m.message == Design(amplitude_rad=0.3, fin_span_m=0.12)


def test_concurrent_writers_threads(tmp_path):
    folder = tmp_path / 'threads'
    with bag.BagWriter(folder, flush_every=50, chunk_size=4096) as writer:
        def work(k):
            for i in range(150):
                writer.write(f'/worker{k}', outcome(i), 1_000_000 * i + k)
        threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    info = bag.bag_info(folder)
    assert info['message_count'] == 600
    assert {t['name']: t['message_count'] for t in info['topics']} == {
        f'/worker{k}': 150 for k in range(4)}
    assert len(read_all(folder)) == 600


# ------------------------------------------------------------------- metadata.yaml

def test_metadata_yaml_content(tmp_path):
    folder = tmp_path / 'meta'
    times = {'/a': [5_000, 9_000, 7_000], '/b': [6_000]}
    with bag.BagWriter(folder, custom_data={'objective': 'eta_paper', 'seed': '7'}) as writer:
        for topic, ts in times.items():
            for t in ts:
                writer.write(topic, outcome(t), t)
    text = (folder / 'metadata.yaml').read_text()
    assert text.startswith('rosbag2_bagfile_information:\n  version: 9\n'
                           '  storage_identifier: mcap\n')
    meta = yaml.safe_load(text)['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == 4
    assert meta['starting_time'] == {'nanoseconds_since_epoch': 5_000}
    assert meta['duration'] == {'nanoseconds': 4_000}
    assert meta['relative_file_paths'] == ['meta_0.mcap']
    assert meta['files'] == [{'path': 'meta_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': 5_000},
                              'duration': {'nanoseconds': 4_000}, 'message_count': 4}]
    assert meta['compression_format'] == '' and meta['compression_mode'] == ''
    assert meta['custom_data'] == {'objective': 'eta_paper', 'seed': '7'}
    assert meta['ros_distro'] == os.environ.get('ROS_DISTRO', '')
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {'/a': 3, '/b': 1}
    for t in meta['topics_with_message_count']:
        tm = t['topic_metadata']
        assert tm['type'] == 'ucika_msgs/msg/EpisodeOutcome'
        assert tm['serialization_format'] == 'cdr'
        assert tm['type_description_hash'] == bag.type_description_hash(tm['type'])
        assert tm['offered_qos_profiles'][0]['reliability'] == 'reliable'
    info = bag.bag_info(folder)
    assert info['start_ns'] == 5_000 and info['end_ns'] == 9_000
    assert info['duration_ns'] == 4_000 and info['types'] == ['ucika_msgs/msg/EpisodeOutcome']
    text = bag.format_bag_info(info)
    assert 'Messages:          4' in text
    assert 'Topic: /a | Type: ucika_msgs/msg/EpisodeOutcome | Count: 3' in text


def test_empty_bag_metadata_matches_rosbag2(tmp_path):
    folder = tmp_path / 'empty'
    bag.BagWriter(folder).close()
    meta = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == 0
    assert meta['topics_with_message_count'] == []
    assert meta['starting_time']['nanoseconds_since_epoch'] == 2**63 - 1
    assert meta['duration']['nanoseconds'] == 0
    assert read_all(folder) == []


def test_existing_non_empty_folder_is_refused(tmp_path):
    folder = tmp_path / 'taken'
    folder.mkdir()
    (folder / 'notes.txt').write_text('x')
    with pytest.raises(FileExistsError):
        bag.BagWriter(folder)
    empty = tmp_path / 'empty_dir'
    empty.mkdir()
    bag.BagWriter(empty).close()
    assert (empty / 'empty_dir_0.mcap').is_file()


def test_resume_adds_the_next_file(tmp_path):
    folder = tmp_path / 'resumed'
    with bag.BagWriter(folder, custom_data={'run': 'a'}) as writer:
        for i in range(3):
            writer.write('/episodes', outcome(i), 100 + i)
    with bag.BagWriter(folder, resume=True) as writer:
        writer.write('/episodes', outcome(3), 50)        # earlier than the first file's
        writer.write('/swarm', swarm_state(1), 200)
    meta = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == ['resumed_0.mcap', 'resumed_1.mcap']
    assert [f['message_count'] for f in meta['files']] == [3, 2]
    assert meta['message_count'] == 5
    assert meta['starting_time']['nanoseconds_since_epoch'] == 50
    assert meta['duration']['nanoseconds'] == 150
    assert meta['custom_data'] == {'run': 'a'}
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {'/episodes': 4, '/swarm': 1}
    assert [m.time_ns for m in read_all(folder)] == [50, 100, 101, 102, 200]


# ------------------------------------------------------------------- crash safety

CHILD = r'''
import sys, time
from ucika_sim import bag
from ucika_msgs.msg import EpisodeOutcome
mode = sys.argv[2]
writer = bag.BagWriter(sys.argv[1], flush_period_s=0.05 if mode == 'period' else None,
                       flush_every=5 if mode == 'every' else None, chunk_size=10**9)
deadline = time.monotonic() + 60
i = 0
marks = 0
while time.monotonic() < deadline and i < 100000:
    writer.write('/episodes', EpisodeOutcome(objective_value=float(i), message='x' * (i % 50)),
                 1_000_000_000 + i)
    if mode == 'explicit' and i % 7 == 6:
        writer.flush()
        print('flushed', i, flush=True)
    elif mode == 'every' and i % 5 == 4:
        print('flushed', i, flush=True)      # the 5th write since the last flush flushed
    elif mode == 'period' and i % 10 == 9:
        time.sleep(0.5)                      # idle: the background thread must flush
        print('flushed', i, flush=True)
        marks += 1
        if marks == 4:
            time.sleep(60)                   # no further write may flush for it
    i += 1
    time.sleep(0.001)
'''


@pytest.mark.parametrize('mode', ['explicit', 'every', 'period'])
def test_sigkilled_writer_leaves_everything_flushed_recoverable(tmp_path, mode):
    folder = tmp_path / f'killed_{mode}'
    proc = subprocess.Popen([sys.executable, '-c', CHILD, str(folder), mode],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    flushed = []
    try:
        deadline = time.monotonic() + 60
        while len(flushed) < 4 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            flushed.append(int(line.split()[1]))
        assert len(flushed) >= 4, proc.stderr.read()
        # it keeps writing (unflushed chunk data in its buffers) until the kill
        time.sleep(0.02)
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    assert not (folder / 'metadata.yaml').exists()
    mcap_file = folder / f'{folder.name}_0.mcap'
    with pytest.raises(bag.BagTruncatedError) as excinfo:
        read_all(folder)
    assert str(mcap_file) in str(excinfo.value) and 'recover_bag' in str(excinfo.value)
    with pytest.raises(bag.BagTruncatedError):
        bag.bag_info(folder)

    result = bag.recover_bag(folder)
    assert os.fspath(result) == str(folder)
    assert result.rebuilt_files == [str(mcap_file)]
    assert (folder / f'{folder.name}_0.mcap.damaged').is_file()
    values = [int(m.message.objective_value) for m in read_all(folder)]
    last = flushed[-1]
    assert values[:last + 1] == list(range(last + 1)), 'a flushed message was lost'
    assert values == list(range(len(values)))
    assert result.message_count == result.salvaged_messages == len(values)
    meta = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(values)
    assert meta['topics_with_message_count'][0]['message_count'] == len(values)
    assert meta['starting_time']['nanoseconds_since_epoch'] == 1_000_000_000
    assert meta['duration']['nanoseconds'] == len(values) - 1
    # recovered file keeps the schema and channel metadata rosbag2 needs
    with open(mcap_file, 'rb') as f:
        summary = make_reader(f).get_summary()
    (channel,) = summary.channels.values()
    assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
    assert summary.schemas[channel.schema_id].name == 'ucika_msgs/msg/EpisodeOutcome'
    # and the recovered bag can be resumed
    with bag.BagWriter(folder, resume=True) as writer:
        writer.write('/episodes', outcome(0), 5_000_000_000)
    assert len(read_all(folder)) == len(values) + 1


def _chunk_message_counts(path):
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
        counts = []
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(index.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            n = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
            counts.append((index.chunk_start_offset, index.chunk_length, n))
    return counts


def test_truncated_files_recover_every_complete_chunk(tmp_path):
    original = tmp_path / 'orig'
    with bag.BagWriter(original, chunk_size=2000) as writer:
        for i in range(120):
            writer.write('/episodes', outcome(i), 10_000 + i)
    path = original / 'orig_0.mcap'
    chunks = _chunk_message_counts(path)
    assert len(chunks) >= 5
    size = path.stat().st_size
    start2, len2, _ = chunks[2]
    cuts = {
        'mid_third_chunk': start2 + len2 // 2,
        'right_after_third_chunk': start2 + len2,
        'in_first_record_header': chunks[0][0] + 4,
        'just_the_footer_missing': size - 20,
    }
    for label, cut in cuts.items():
        bag_dir = tmp_path / label
        shutil.copytree(original, bag_dir)
        (bag_dir / 'metadata.yaml').unlink()
        mcap_file = bag_dir / 'orig_0.mcap'
        os.rename(mcap_file, bag_dir / f'{label}_0.mcap')
        mcap_file = bag_dir / f'{label}_0.mcap'
        with open(mcap_file, 'r+b') as f:
            f.truncate(cut)
        with pytest.raises(bag.BagTruncatedError):
            read_all(bag_dir)
        expected = sum(n for start, length, n in chunks if start + length <= cut)
        result = bag.recover_bag(bag_dir)
        got = read_all(bag_dir)
        assert len(got) == expected == result.message_count, label
        assert [int(m.message.objective_value) for m in got] == list(range(expected)), label
        if label != 'just_the_footer_missing':
            assert result.problems, label
        assert bag.bag_info(bag_dir)['message_count'] == expected


def test_corrupted_middle_gives_a_clear_error_or_the_right_data(tmp_path):
    original = tmp_path / 'good'
    with bag.BagWriter(original, chunk_size=3000) as writer:
        for i in range(150):
            writer.write('/episodes', outcome(i), 1_000 + i)
            if i % 5 == 0:
                writer.write('/swarm', swarm_state(i), 1_000 + i)
    reference = [(m.topic, m.time_ns, m.message) for m in read_all(original, decode='raw')]
    size = (original / 'good_0.mcap').stat().st_size
    rng = random.Random(2024)
    errors = 0
    for trial in range(40):
        bag_dir = tmp_path / f'bad{trial}'
        shutil.copytree(original, bag_dir)
        path = bag_dir / 'good_0.mcap'
        data = bytearray(path.read_bytes())
        at = rng.randrange(size // 4, 3 * size // 4)
        n = rng.randrange(4, 64)
        data[at:at + n] = bytes(rng.randrange(256) for _ in range(n))
        path.write_bytes(bytes(data))
        try:
            got = [(m.topic, m.time_ns, m.message) for m in read_all(bag_dir, decode='raw')]
            list(bag.read_bag(bag_dir))      # and it decodes
        except bag.BagCorruptError as exc:
            errors += 1
            assert str(path) in str(exc)
            assert exc.path == str(path)
            # whatever is left intact can be salvaged into a valid file
            result = bag.recover_bag(bag_dir)
            salvaged = [(m.topic, m.time_ns, m.message) for m in read_all(bag_dir, decode='raw')]
            assert set(salvaged) <= set(reference)
            assert len(salvaged) == result.message_count
        else:
            assert got == reference, f'trial {trial}: damaged data was read as valid'
    assert errors >= 20


def test_damaged_summary_is_caught_by_its_crc(tmp_path):
    folder = tmp_path / 'summary'
    with bag.BagWriter(folder) as writer:
        writer.write('/episodes', outcome(1), 1)
    path = folder / 'summary_0.mcap'
    data = bytearray(path.read_bytes())
    summary_start = struct.unpack_from('<Q', data, len(data) - 8 - 29 + 9)[0]   # footer
    at = data.index(b'/episodes', summary_start)     # the repeated channel record
    data[at + 8] = ord('z')
    path.write_bytes(bytes(data))
    with pytest.raises(bag.BagCorruptError, match='summary section fails its CRC'):
        read_all(folder)
    result = bag.recover_bag(folder)              # the data section is intact
    assert [m.topic for m in read_all(folder)] == ['/episodes']
    assert result.message_count == 1


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / 'junk.mcap'
    path.write_bytes(b'hello world, this is not a bag' * 10)
    with pytest.raises(bag.BagCorruptError) as excinfo:
        read_all(path)
    assert 'not an MCAP file' in str(excinfo.value)
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    with pytest.raises(bag.BagCorruptError):
        read_all(empty)


def test_cli_info_and_recover(tmp_path, capsys):
    cli = bag_cli
    folder = tmp_path / 'cli'
    with bag.BagWriter(folder) as writer:
        writer.write('/episodes', outcome(1), 1_000_000_000)
    assert cli.main(['info', str(folder)]) == 0
    out = capsys.readouterr().out
    assert 'Storage id:        mcap' in out and 'Count: 1' in out
    assert cli.main(['recover', str(folder)]) == 0
    assert '1 messages' in capsys.readouterr().out
    assert cli.main(['info', str(tmp_path / 'missing')]) == 1


# ------------------------------------------------------------------- hostile bags

def _killed_copy(src_folder, dest):
    """``dest``: the bag's file cut to two thirds, as a killed writer leaves one."""
    data = (src_folder / f'{src_folder.name}_0.mcap').read_bytes()
    dest.write_bytes(data[:len(data) * 2 // 3])
    return dest


def _edit_meta(folder, edit):
    path = folder / 'metadata.yaml'
    doc = yaml.safe_load(path.read_text())
    edit(doc['rosbag2_bagfile_information'])
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def _cli(argv, capsys):
    """(exit status, stdout, stderr lines) of ucika-bag in this process."""
    try:
        rc = bag_cli.main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    captured = capsys.readouterr()
    return rc, captured.out, captured.err.splitlines()


@pytest.mark.parametrize('kind', ['dotdot', 'absolute', 'symlink'])
def test_files_outside_the_bag_folder_are_never_touched(tmp_path, kind, capsys):
    folder = tmp_path / 'run' / 'bag'
    with bag.BagWriter(folder, chunk_size=2000) as writer:
        for i in range(40):
            writer.write('/episodes', outcome(i), 1_000 + i)
    outside = _killed_copy(folder, tmp_path / 'precious.mcap')
    before = (outside.read_bytes(), outside.stat().st_mtime_ns)
    entry = {'dotdot': '../../precious.mcap', 'absolute': str(outside),
             'symlink': 'bag_1.mcap'}[kind]
    if kind == 'symlink':
        os.symlink(outside, folder / entry)
    _edit_meta(folder, lambda m: m['relative_file_paths'].append(entry))

    for action in (lambda: bag.recover_bag(folder), lambda: read_all(folder),
                   lambda: bag.bag_info(folder),
                   lambda: bag.BagWriter(folder, resume=True)):
        with pytest.raises(bag.BagCorruptError) as excinfo:
            action()
        assert repr(entry) in str(excinfo.value)
        assert not excinfo.value.recoverable
    rc, _out, err = _cli(['recover', folder], capsys)
    assert rc == 1 and len(err) == 1 and repr(entry) in err[0]
    assert (outside.read_bytes(), outside.stat().st_mtime_ns) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['precious.mcap', 'run']
    # a link in the folder that metadata.yaml does not list is refused as well
    if kind == 'symlink':
        (folder / 'metadata.yaml').unlink()
        with pytest.raises(bag.BagCorruptError, match='outside the bag folder'):
            bag.recover_bag(folder)
        assert (outside.read_bytes(), outside.stat().st_mtime_ns) == before


def test_info_checks_the_files_against_the_metadata(tmp_path, capsys):
    folder = tmp_path / 'checked'
    with bag.BagWriter(folder, chunk_size=2000) as writer:
        for i in range(40):
            writer.write('/episodes', outcome(i), 1_000 + i)
    good = tmp_path / 'good'
    shutil.copytree(folder, good)

    _edit_meta(folder, lambda m: m.update(message_count=41))
    with pytest.raises(bag.BagCorruptError, match='message_count is 41, the files hold 40') \
            as excinfo:
        bag.bag_info(folder)
    assert excinfo.value.recoverable
    rc, out, err = _cli(['info', folder], capsys)
    assert rc == 1 and out == '' and len(err) == 1
    assert err[0].endswith(f'damaged: run ucika-bag recover {folder}')
    bag.recover_bag(folder)
    assert _cli(['info', folder], capsys)[0] == 0

    # a damaged chunk: the summary still counts its messages, the chunk's CRC fails
    shutil.rmtree(folder)
    shutil.copytree(good, folder)
    path = folder / 'checked_0.mcap'
    with open(path, 'rb') as f:
        first = min(c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes)
    data = bytearray(path.read_bytes())
    data[first + 200] ^= 0xFF
    path.write_bytes(bytes(data))
    rc, out, err = _cli(['info', folder], capsys)
    assert rc == 1 and len(err) == 1 and f'chunk at byte {first} is damaged' in err[0]
    assert 'damaged: run ucika-bag recover' in err[0]

    # a per-topic count that the files do not bear out
    shutil.rmtree(folder)
    shutil.copytree(good, folder)
    _edit_meta(folder, lambda m: m['topics_with_message_count'][0].update(message_count=3))
    with pytest.raises(bag.BagCorruptError, match='topic /episodes'):
        bag.bag_info(folder)


@pytest.mark.parametrize('fraction', [0.0, 0.05, 0.3, 0.6, 0.95])
def test_cli_half_written_metadata_is_one_line(tmp_path, capsys, fraction):
    folder = tmp_path / 'half'
    with bag.BagWriter(folder) as writer:
        writer.write('/episodes', outcome(1), 1_000)
    path = folder / 'metadata.yaml'
    text = path.read_bytes()
    path.write_bytes(text[:int(len(text) * fraction)])
    for command in ('info', 'echo'):
        rc, out, err = _cli([command, folder], capsys)
        assert rc == 1 and out == '', command
        assert len(err) == 1 and err[0].startswith(f'ucika-bag: {path}: '), err
        assert err[0].endswith(f'damaged: run ucika-bag recover {folder}')
    # recovery regenerates it
    bag.recover_bag(folder)
    assert _cli(['info', folder], capsys)[0] == 0


def test_cli_echo_does_not_pass_over_messages_silently(tmp_path, capsys):
    folder = tmp_path / 'unlisted'
    with bag.BagWriter(folder) as writer:
        for i in range(3):
            writer.write('/episodes', outcome(i), 1_000 + i)
    _edit_meta(folder, lambda m: m.update(relative_file_paths=[], files=[], message_count=0,
                                          topics_with_message_count=[]))
    rc, out, err = _cli(['echo', folder], capsys)
    assert rc == 1 and out == ''
    assert len(err) == 1 and 'unlisted_0.mcap is in the bag folder but not in' in err[0]

    empty = tmp_path / 'empty'
    empty.mkdir()
    for command in ('info', 'echo', 'recover'):
        rc, out, err = _cli([command, empty], capsys)
        assert rc == 1 and len(err) == 1 and 'not a bag' in err[0], command


def test_cli_echo_count_and_topic_are_checked(tmp_path, capsys):
    folder = tmp_path / 'topics'
    with bag.BagWriter(folder) as writer:
        for i in range(4):
            writer.write('/episodes', outcome(i), 1_000 + i)
        writer.write('/swarm', swarm_state(1), 2_000)
    rc, out, err = _cli(['echo', folder, '-n', '-5'], capsys)
    assert rc == 2 and out == '' and len(err) == 1 and '-5 is negative' in err[0]
    rc, out, err = _cli(['echo', folder, '-n', '2'], capsys)
    assert rc == 0 and len(out.splitlines()) == 2
    rc, out, err = _cli(['echo', folder, '-n', '0'], capsys)
    assert rc == 0 and out == ''
    rc, out, err = _cli(['echo', folder, '-t', '/swarm'], capsys)
    assert rc == 0 and len(out.splitlines()) == 1 and '/swarm' in out
    rc, out, err = _cli(['echo', folder, '-t', '/swarms', '-t', '/episodes'], capsys)
    assert rc == 1 and out == '' and len(err) == 1
    assert 'no topic /swarms' in err[0] and 'its topics: /episodes, /swarm' in err[0]


# ------------------------------------------------------------------- disk errors

@pytest.fixture
def small_disk(tmp_path):
    """A 64 KiB tmpfs (mounting needs root); unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip('the disk-full and read-only cases mount a small tmpfs, which needs root')
    mount_point = tmp_path / 'disk'
    mount_point.mkdir()
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=64k', 'tmpfs',
                           str(mount_point)], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here ({done.stderr.strip()}), which the disk-full '
                    'and read-only cases need')
    try:
        yield mount_point
    finally:
        if subprocess.run(['umount', str(mount_point)], capture_output=True,
                          check=False).returncode:
            subprocess.run(['umount', '-l', str(mount_point)], capture_output=True, check=False)


def test_writer_on_a_full_disk_names_the_file_and_keeps_what_was_flushed(tmp_path, small_disk):
    import errno
    folder = small_disk / 'full'
    writer = bag.BagWriter(folder, flush_period_s=None, flush_every=5, chunk_size=10**9)
    flushed = 0
    with pytest.raises(bag.BagWriteError) as excinfo:
        for i in range(10_000):
            writer.write('/episodes', EpisodeOutcome(objective_value=float(i), message='x' * 400),
                         1_000 + i)
            if (i + 1) % 5 == 0:
                flushed = i + 1
    error = excinfo.value
    assert isinstance(error, OSError) and error.errno == errno.ENOSPC
    assert str(error).startswith(f'{writer.file_path}: cannot write (No space left on device)')
    assert flushed >= 10
    # nothing more is written after the failure: the file stays a clean prefix
    with pytest.raises(bag.BagWriteError, match='an earlier write failed'):
        writer.write('/episodes', outcome(0), 99_999)
    writer.close()
    assert not (folder / 'metadata.yaml').exists()
    copy = tmp_path / 'full'
    shutil.copytree(folder, copy)
    result = bag.recover_bag(copy)
    values = [int(m.message.objective_value) for m in read_all(copy)]
    assert values[:flushed] == list(range(flushed)), 'a flushed message was lost'
    assert result.message_count == len(values)


def test_writer_and_cli_on_a_read_only_disk(small_disk, capsys):
    folder = small_disk / 'ro'
    with bag.BagWriter(folder) as writer:
        writer.write('/episodes', outcome(1), 1_000)
    subprocess.run(['mount', '-o', 'remount,ro', str(small_disk)], check=True)
    with pytest.raises(bag.BagWriteError, match=f'{small_disk / "new"}: cannot create the bag '
                                                r'folder \(Read-only file system\)'):
        bag.BagWriter(small_disk / 'new')
    rc, _out, err = _cli(['recover', folder], capsys)
    assert rc == 1 and len(err) == 1
    assert err[0] == f'ucika-bag: {folder}/metadata.yaml: cannot write metadata ' \
                     '(Read-only file system)'
    assert _cli(['info', folder], capsys)[0] == 0    # reading needs no write access


def test_writer_that_cannot_close_leaves_a_recoverable_file(tmp_path, small_disk):
    folder = small_disk / 'closing'
    writer = bag.BagWriter(folder, flush_period_s=None, chunk_size=10**9)
    for i in range(20):
        writer.write('/episodes', EpisodeOutcome(objective_value=float(i)), 1_000 + i)
    writer.flush()
    for i in range(20, 200):      # held in the open chunk until close
        writer.write('/episodes', EpisodeOutcome(objective_value=float(i), message='y' * 300),
                     1_000 + i)
    filler = small_disk / 'filler'
    with open(filler, 'wb', buffering=0) as f, pytest.raises(OSError):
        while True:
            f.write(b'\0' * 4096)
    with pytest.raises(bag.BagWriteError, match='No space left on device') as excinfo:
        writer.close()
    assert excinfo.value.path == writer.file_path
    assert writer.closed
    writer.close()                # once is enough: no second error
    assert sorted(p.name for p in folder.iterdir()) == ['closing_0.mcap']
    filler.unlink()
    result = bag.recover_bag(folder)
    values = [int(m.message.objective_value) for m in read_all(folder)]
    assert values[:20] == list(range(20)) and result.message_count == len(values)


def test_recovery_does_not_write_through_a_planted_temporary_link(tmp_path):
    folder = tmp_path / 'planted'
    with bag.BagWriter(folder, chunk_size=2000) as writer:
        for i in range(40):
            writer.write('/episodes', outcome(i), 1_000 + i)
    (folder / 'metadata.yaml').unlink()
    _killed_copy(folder, folder / 'planted_0.mcap.cut')
    os.replace(folder / 'planted_0.mcap.cut', folder / 'planted_0.mcap')
    outside = tmp_path / 'precious.txt'
    outside.write_text('keep me')
    os.symlink(outside, folder / 'metadata.yaml.tmp')
    result = bag.recover_bag(folder)
    assert outside.read_text() == 'keep me'
    assert result.message_count > 0
    assert not (folder / 'metadata.yaml').is_symlink()
    assert bag.bag_info(folder)['message_count'] == result.message_count


def test_a_resumed_writer_that_died_is_found_and_recovered(tmp_path):
    folder = tmp_path / 'twice'
    with bag.BagWriter(folder) as writer:
        for i in range(3):
            writer.write('/episodes', outcome(i), 1_000 + i)
    listed_before = (folder / 'metadata.yaml').read_bytes()
    # the second run flushes, then dies: its file has no footer and
    # metadata.yaml (written on close) still lists the first file only
    writer = bag.BagWriter(folder, resume=True, flush_period_s=None)
    for i in range(3, 6):
        writer.write('/episodes', outcome(i), 1_000 + i)
    writer.flush()
    unfinished = (folder / 'twice_1.mcap').read_bytes()
    writer.close()
    (folder / 'twice_1.mcap').write_bytes(unfinished)
    (folder / 'metadata.yaml').write_bytes(listed_before)

    with pytest.raises(bag.BagTruncatedError) as excinfo:
        read_all(folder)
    assert excinfo.value.path == str(folder / 'twice_1.mcap')
    with pytest.raises(bag.BagTruncatedError):
        bag.BagWriter(folder, resume=True)
    bag.recover_bag(folder)
    assert [m.time_ns for m in read_all(folder)] == [1_000 + i for i in range(6)]
    with bag.BagWriter(folder, resume=True) as writer:
        writer.write('/episodes', outcome(6), 1_006)
    assert bag.bag_info(folder)['message_count'] == 7


def test_the_salvageable_count_is_what_recover_keeps_and_more_than_the_last_flush(tmp_path):
    """A writer killed between flushes: the chunks that filled up since its last flush reached the file, so the
    count of its last flush is short; salvageable_message_count, which writes nothing, is what recover keeps."""
    import shutil

    from ucika_sim.bag import bag_info, recover_bag, salvageable_message_count

    folder = tmp_path / 'killed'
    writer = bag.BagWriter(folder, flush_period_s=None, chunk_size=2048, background_flush=False)
    for i in range(300):
        writer.write('/fish/pose', pose(i), 1_700_000_000_000_000_000 + i)
        if i == 20:
            writer.flush()
    flushed = writer.flushed_message_count
    writer._file.flush()  # what the OS holds of a writer that is killed now; no footer
    path = writer.file_path
    shutil.copy(path, tmp_path / 'copy.mcap')
    writer._file.close()
    counted = salvageable_message_count(tmp_path / 'copy.mcap')
    assert flushed == 21 < counted < 300
    shutil.copy(tmp_path / 'copy.mcap', path)
    recover_bag(folder)
    assert bag_info(folder)['message_count'] == counted
