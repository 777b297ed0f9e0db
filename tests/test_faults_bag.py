"""Hostile and damaged bags given to ``ucika-bag``: each must fail cleanly.

Every case runs the installed CLI in a subprocess (what a user sees, and a
hang cannot stall the suite) on a copy of one good bag that the case damages.
A case passes when the command exits non-zero, stderr is exactly one line
``ucika-bag: ...`` naming what is wrong, there is no traceback, and no file
changed: neither a sibling file next to the bag folder (what a traversal entry
would reach) nor, for a command that failed, anything inside the bag.

The module ends with one summary line: cases tried, handled with a clear
error, crashes, hangs, data lost.
"""

import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from std_msgs.msg import String

from ucika_msgs.msg import EpisodeOutcome
from ucika_sim import bag

from fault_helpers import count_case, fill, mounted_tmpfs, new_tally, remount, snapshot, summary_fixture

TIMEOUT_S = 60
N_EPISODES = 60

_tally = new_tally(silently_wrong=True)

fault_summary = summary_fixture('bag', _tally)


@pytest.fixture(scope='module')
def good_bag(tmp_path_factory):
    """A closed bag of several chunks and two topics, and the same file left truncated
    (as a killed writer leaves it) to serve as the sibling a traversal would reach."""
    root = tmp_path_factory.mktemp('good')
    folder = root / 'bag'
    with bag.BagWriter(folder, chunk_size=2000, ros_distro='jazzy') as writer:
        writer.write('/settings', String(data='{"seed": 1}'), 1_000)
        for i in range(N_EPISODES):
            writer.write('/episodes', EpisodeOutcome(objective_value=float(i),
                                                     message=f'episode {i}'), 2_000 + i)
    data = (folder / 'bag_0.mcap').read_bytes()
    killed = root / 'killed.mcap'
    killed.write_bytes(data[:len(data) * 2 // 3])
    return folder, killed


def _run(args):
    return subprocess.run([sys.executable, '-m', 'ucika_sim.cli.bag', *args],
                          capture_output=True, text=True, timeout=TIMEOUT_S, check=False)


def _meta(folder: Path):
    return yaml.safe_load((folder / 'metadata.yaml').read_text())


def _set_meta(folder: Path, doc):
    (folder / 'metadata.yaml').write_text(yaml.safe_dump(doc, sort_keys=False))


def _chunk_offsets(path: Path):
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


def _flip(path: Path, at: int):
    data = bytearray(path.read_bytes())
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))


# ------------------------------------------------------------------ the damage
# Each maker damages the bag copy in ``case`` (a dict with 'bag', 'sibling',
# 'root') and returns the text stderr must contain to name what is wrong.

def _traversal(kind):
    def make(case):
        folder, sibling = case['bag'], case['sibling']
        doc = _meta(folder)
        info = doc['rosbag2_bagfile_information']
        if kind == 'dotdot':
            entry = '../sibling.mcap'
        elif kind == 'deep_dotdot':
            entry = 'sub/../../sibling.mcap'
        elif kind == 'absolute':
            entry = str(sibling)
        else:   # a link inside the folder that leads out of it
            entry = 'bag_1.mcap'
            os.symlink(sibling, folder / entry)
        info['relative_file_paths'].append(entry)
        info['files'].append(dict(info['files'][0], path=entry))
        _set_meta(folder, doc)
        return entry
    return make


def _half_metadata(fraction):
    def make(case):
        path = case['bag'] / 'metadata.yaml'
        text = path.read_bytes()
        path.write_bytes(text[:int(len(text) * fraction)])
        return 'metadata.yaml'
    return make


def _garbage_metadata(content):
    def make(case):
        (case['bag'] / 'metadata.yaml').write_bytes(content)
        return 'metadata.yaml'
    return make


def _truncated(where):
    def make(case):
        path = case['bag'] / 'bag_0.mcap'
        size = path.stat().st_size
        chunks = _chunk_offsets(path)
        cut = {'empty': 0, 'in_magic': 5, 'mid_chunk': chunks[1][0] + chunks[1][1] // 2,
               'half': size // 2, 'last_byte': size - 1, 'in_footer': size - 20}[where]
        with open(path, 'r+b') as f:
            f.truncate(cut)
        return 'bag_0.mcap'
    return make


def _flipped(where):
    def make(case):
        path = case['bag'] / 'bag_0.mcap'
        data = path.read_bytes()
        size = len(data)
        chunks = _chunk_offsets(path)
        summary_start = struct.unpack_from('<Q', data, size - 8 - 29 + 9)[0]
        at = {'magic': 1,
              'header_profile': data.index(b'ros2'),
              'first_chunk_data': chunks[0][0] + chunks[0][1] // 2,
              'last_chunk_data': chunks[-1][0] + chunks[-1][1] - 12,
              'summary_channel': data.index(b'/episodes', summary_start) + 3,
              'footer_crc': size - 8 - 2}[where]
        _flip(path, at)
        return 'bag_0.mcap'
    return make


def _edited_count(case):
    doc = _meta(case['bag'])
    doc['rosbag2_bagfile_information']['message_count'] += 5
    _set_meta(case['bag'], doc)
    return 'message_count'


FORGED_COUNT = 10 ** 15


def _forged_unchunked_count(case):
    """The bag rewritten unchunked (messages in the data section, as mcap allows), its summary's
    message count forged to 10^15 and metadata.yaml told the same lie; before, info believed it."""
    import struct
    import zlib

    from mcap.reader import make_reader
    from mcap.writer import Writer

    path = case['bag'] / 'bag_0.mcap'
    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        items = list(reader.iter_messages(log_time_order=False))
    with open(path, 'wb') as out:
        writer = Writer(out, use_chunking=False)
        writer.start(profile=header.profile, library=header.library)
        schemas, channels = {}, {}
        for schema, channel, message in items:
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas[schema.id], channel.metadata)
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    data = bytearray(path.read_bytes())
    footer = len(data) - 8 - 29
    summary_start, _, crc = struct.unpack_from('<QQI', data, footer + 9)
    position = summary_start
    while position < footer:
        opcode, length = struct.unpack_from('<BQ', data, position)
        if opcode == 0x0B:  # Statistics: its message_count comes first
            struct.pack_into('<Q', data, position + 9, FORGED_COUNT)
        position += 9 + length
    if crc:
        struct.pack_into('<I', data, footer + 25, zlib.crc32(bytes(data[summary_start:footer + 25])))
    path.write_bytes(bytes(data))
    doc = _meta(case['bag'])
    info = doc['rosbag2_bagfile_information']
    info['message_count'] = FORGED_COUNT
    for entry in info['files']:
        entry['message_count'] = FORGED_COUNT
    _set_meta(case['bag'], doc)
    return f'the file holds {N_EPISODES + 1} messages, the summary statistics say {FORGED_COUNT}'


def _no_files_listed(case):
    doc = _meta(case['bag'])
    info = doc['rosbag2_bagfile_information']
    info['relative_file_paths'] = []
    info['files'] = []
    _set_meta(case['bag'], doc)
    return 'bag_0.mcap'


def _empty_dir(case):
    shutil.rmtree(case['bag'])
    case['bag'].mkdir()
    return 'not a bag'


def _missing(case):
    shutil.rmtree(case['bag'])
    return 'no bag at'


def _as_is(expect):
    def make(case):
        return expect
    return make


CASES = []


def _case(name, maker, *commands, repairable=False):
    """``repairable``: recover fixes this damage, so the error must say to run it."""
    for command in commands:
        CASES.append(pytest.param(maker, command, repairable, id=f'{name}-{command[0]}'))


for _kind in ('dotdot', 'deep_dotdot', 'absolute', 'symlink'):
    _case(f'traversal_{_kind}', _traversal(_kind), ['recover'], ['info'], ['echo'])
for _fraction in (0.0, 0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 0.97):
    _case(f'half_metadata_{_fraction:g}', _half_metadata(_fraction), ['info'], ['echo'],
          repairable=True)
_case('garbage_metadata_binary', _garbage_metadata(bytes(range(256)) * 4), ['info'], ['echo'])
_case('garbage_metadata_list', _garbage_metadata(b'- 1\n- 2\n'), ['info'])
_case('garbage_metadata_scalar', _garbage_metadata(b'rosbag2_bagfile_information: 5\n'),
      ['info'])
_case('garbage_metadata_wrong_type',
      _garbage_metadata(b'rosbag2_bagfile_information:\n  version: nine\n'), ['info'])
_case('edited_message_count', _edited_count, ['info'], ['echo'], repairable=True)
_case('no_files_listed', _no_files_listed, ['info'], ['echo'], repairable=True)
_case('forged_unchunked_count', _forged_unchunked_count, ['info'])
# a file cut inside its magic holds nothing to salvage; the error says so instead
for _where in ('empty', 'in_magic'):
    _case(f'truncated_{_where}', _truncated(_where), ['info'], ['echo'])
for _where in ('mid_chunk', 'half', 'last_byte', 'in_footer'):
    _case(f'truncated_{_where}', _truncated(_where), ['info'], ['echo'], repairable=True)
for _where in ('magic', 'header_profile'):
    _case(f'flipped_{_where}', _flipped(_where), ['info'], ['echo'])
for _where in ('first_chunk_data', 'last_chunk_data', 'summary_channel', 'footer_crc'):
    _case(f'flipped_{_where}', _flipped(_where), ['info'], ['echo'], repairable=True)
_case('empty_dir', _empty_dir, ['info'], ['echo'], ['recover'])
_case('missing_path', _missing, ['info'], ['echo'], ['recover'])
_case('negative_n', _as_is('-n'), ['echo', '-n', '-5'])
_case('wrong_topic', _as_is('/nope'), ['echo', '-t', '/nope'])


def _check(case, command, expect):
    """Run the command; count and assert the outcome."""
    folder = case['bag']
    before_sibling = snapshot(case['sibling'])
    before_bag = snapshot(folder)
    try:
        result = _run([command[0], str(folder), *command[1:]])
    except subprocess.TimeoutExpired:
        count_case(_tally, False, hung=True)
        pytest.fail(f'ucika-bag {command[0]} did not finish within {TIMEOUT_S} s')
    lost = snapshot(case['sibling']) != before_sibling or snapshot(folder) != before_bag
    crashed = 'Traceback' in result.stderr or result.returncode not in (1, 2)
    lines = result.stderr.splitlines()
    clear = (result.returncode != 0 and len(lines) == 1 and lines[0].startswith('ucika-bag: ')
             and expect in lines[0])
    count_case(_tally, clear, crashed, wrong=result.returncode == 0, lost=lost)  # wrong: a damaged bag taken as whole
    assert result.returncode != 0, f'exit 0; stdout: {result.stdout[:500]}'
    assert not crashed, result.stderr
    assert len(lines) == 1 and lines[0].startswith('ucika-bag: '), result.stderr
    assert expect in lines[0], lines[0]
    assert not lost, 'a file changed'
    return lines[0]


@pytest.mark.parametrize('maker, command, repairable', CASES)
def test_fault(tmp_path, good_bag, maker, command, repairable):
    folder, killed = good_bag
    case = {'root': tmp_path, 'bag': tmp_path / 'bag', 'sibling': tmp_path / 'sibling.mcap'}
    shutil.copytree(folder, case['bag'])
    shutil.copyfile(killed, case['sibling'])
    expect = maker(case)
    line = _check(case, command, expect)
    if repairable:
        assert line.endswith(f'damaged: run ucika-bag recover {case["bag"]}'), line
    if command[:2] == ['echo', '-t']:
        assert 'its topics: /episodes, /settings' in line, line


# ------------------------------------------------------------------ the disk

@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs at tmp_path/'fs' (needs root and mount permission)."""
    with mounted_tmpfs(tmp_path / 'fs', '64k') as mount_point:
        yield mount_point


def _killed_bag_on(mount_point, good_bag):
    """The bag folder on the tmpfs, its file cut as a killed writer leaves it."""
    _folder, killed = good_bag
    target = mount_point / 'bag'
    target.mkdir()
    shutil.copyfile(killed, target / 'bag_0.mcap')
    sibling = mount_point / 'sibling.mcap'
    sibling.write_bytes(b'not part of the bag')
    return {'root': mount_point, 'bag': target, 'sibling': sibling}


def test_fault_recover_on_a_full_disk(small_tmpfs, good_bag):
    case = _killed_bag_on(small_tmpfs, good_bag)
    fill(small_tmpfs, leave=4096)
    line = _check(case, ['recover'], 'No space left on device')
    assert 'bag_0.mcap' in line
    # the partial rebuilt copy is not left behind, the original is untouched
    assert sorted(p.name for p in case['bag'].iterdir()) == ['bag_0.mcap']


def test_fault_recover_on_a_read_only_disk(small_tmpfs, good_bag):
    case = _killed_bag_on(small_tmpfs, good_bag)
    remount(small_tmpfs, 'ro')
    line = _check(case, ['recover'], 'Read-only file system')
    assert str(case['bag']) in line
