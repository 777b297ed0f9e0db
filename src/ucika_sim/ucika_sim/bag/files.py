"""Reading MCAP files defensively: an mmap-backed stream, footer and summary checks.

A corrupt length field cannot make a read allocate more than the file holds;
the summary CRC of the footer is verified (mcap's reader skips it, and a
damaged repeated channel record would otherwise rename a topic silently).
"""

from __future__ import annotations

import io
import mmap
import os
import re
import struct
import zlib
from typing import Dict, List, Optional, Tuple

from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Header, Message
from mcap.stream_reader import breakup_chunk

from .errors import BagCorruptError, BagTruncatedError
from .layout import MCAP_MAGIC, MCAP_PROFILE
from .metadata import FileInfo, TopicInfo, check_in_folder, listed_files, read_metadata_yaml
from .qos import parse_qos_yaml

class MappedFile:
    """A read-only seekable stream over an mmap: a corrupt record length cannot make a
    read allocate more than what is left of the file. (Not an io.RawIOBase: mcap's
    StreamReader would wrap that in a BufferedReader that closes it when collected.)"""

    def __init__(self, path: str):
        self._file = open(path, 'rb')
        size = os.fstat(self._file.fileno()).st_size
        self.size = size
        self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ) if size else None
        self._pos = 0

    def readable(self):
        return True

    def seekable(self):
        return True

    def tell(self):
        return self._pos

    def seek(self, offset, whence=io.SEEK_SET):
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self.size}[whence]
        self._pos = max(0, base + offset)
        return self._pos

    def read(self, n=-1):
        if self._map is None or self._pos >= self.size:
            return b''
        end = self.size if n is None or n < 0 else min(self.size, self._pos + n)
        data = self._map[self._pos:end]
        self._pos = end
        return data

    def view(self, start, end) -> bytes:
        return self._map[start:end] if self._map is not None else b''

    def close(self):
        if self._map is not None:
            self._map.close()
            self._map = None
        self._file.close()


def check_file_ends(stream: MappedFile, path: str):
    if stream.size < len(MCAP_MAGIC) or stream.view(0, len(MCAP_MAGIC)) != MCAP_MAGIC:
        raise BagCorruptError(path, 'not an MCAP file (no MCAP magic at the start)',
                              hint='this file cannot be salvaged')
    if stream.size < 2 * len(MCAP_MAGIC) + 29 or stream.view(stream.size - 8, stream.size) != MCAP_MAGIC:
        raise BagTruncatedError(
            path, 'the file does not end with the MCAP footer and magic: its summary is '
                  'missing, the writer was killed or is still writing')


_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4


def check_footer(stream: MappedFile, path: str):
    """Parse the footer and verify the summary CRC (mcap's reader does not)."""
    size = stream.size
    foot_at = size - len(MCAP_MAGIC) - _FOOTER_SIZE
    opcode, length, summary_start, summary_offset_start, crc = struct.unpack(
        '<BQQQI', stream.view(foot_at, size - len(MCAP_MAGIC)))
    if opcode != 0x02 or length != 20:
        raise BagCorruptError(path, 'the footer record is damaged')
    if summary_start > foot_at or summary_offset_start > foot_at or (
            summary_offset_start and summary_offset_start < summary_start):
        raise BagCorruptError(path, 'the footer points outside the file')
    if crc:
        computed = zlib.crc32(stream.view(summary_start, foot_at) if summary_start else b'')
        computed = zlib.crc32(struct.pack('<BQQQ', 0x02, 20, summary_start,
                                          summary_offset_start), computed)
        if computed != crc:
            raise BagCorruptError(path, 'the summary section fails its CRC check')


def bag_files(path: str) -> Tuple[Optional[str], List[str]]:
    """(bag folder or None, the .mcap files to read, in bag order).

    A folder's files are those metadata.yaml lists, then any other .mcap file in
    it: a resumed writer that died left its file unlisted (metadata.yaml is
    written on close), and reading past it would hide that file's messages and
    the need to recover it."""
    path = os.fspath(path)
    if os.path.isfile(path):
        return None, [path]
    if not os.path.isdir(path):
        raise FileNotFoundError(f'no bag at {path}')
    meta = read_metadata_yaml(path)
    if meta is not None:
        files = listed_files(path, meta)
        missing = [f for f in files if not os.path.isfile(f)]
        if missing:
            raise BagCorruptError(missing[0], 'listed in metadata.yaml but missing',
                                  hint=f'recover_bag({path!r}) regenerates metadata.yaml '
                                       'from the files present', recoverable=True)
    else:
        files = []
    listed = {os.path.realpath(f) for f in files}
    files += [f for f in check_in_folder(path, mcap_files_in(path))
              if os.path.realpath(f) not in listed]
    return path, files


def file_index(name: str) -> Tuple[int, str]:
    match = re.search(r'_(\d+)\.mcap\Z', name)
    return (int(match.group(1)) if match else 2**62, name)


def mcap_files_in(folder: str) -> List[str]:
    names = sorted((n for n in os.listdir(folder) if n.endswith('.mcap')), key=file_index)
    return [os.path.join(folder, n) for n in names]


def summarize_file(path: str, verify: bool = False) -> FileInfo:
    """Per-file counts and times from the summary (a full scan if it has no statistics).

    ``verify`` also checks the header's profile and every chunk (framing, CRC,
    message count against the statistics), so the counts are what the file holds."""
    stream = MappedFile(path)
    try:
        check_file_ends(stream, path)
        check_footer(stream, path)
        try:
            reader = make_reader(stream)
            summary = reader.get_summary()
        except Exception as exc:
            raise BagCorruptError(path, f'the summary section is unreadable ({exc})') from exc
        if summary is None:
            raise BagCorruptError(path, 'the file has no summary section')
        stats = summary.statistics
        if verify:
            _verify_data_section(stream, path, summary)
        counts: Dict[int, int] = {}
        info = FileInfo(path=os.path.basename(path))
        if stats is not None:
            counts = dict(stats.channel_message_counts)
            info.message_count = stats.message_count
            if stats.message_count:
                info.start_ns, info.end_ns = stats.message_start_time, stats.message_end_time
        else:
            try:
                for _schema, channel, message in reader.iter_messages(log_time_order=False):
                    counts[channel.id] = counts.get(channel.id, 0) + 1
                    info.message_count += 1
                    info.start_ns = min(info.start_ns, message.log_time)
                    info.end_ns = max(info.end_ns, message.log_time)
            except Exception as exc:
                raise BagCorruptError(path, f'the data section is damaged ({exc})') from exc
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            info.topics.append(topic_from_channel(channel, schema, counts.get(channel.id, 0)))
        return info
    finally:
        stream.close()


def _verify_data_section(stream: MappedFile, path: str, summary):

    opcode, length = struct.unpack('<BQ', stream.view(8, 17))
    try:
        if opcode != 0x01 or 17 + length > stream.size:
            raise ValueError('no header record after the magic')
        header = Header.read(ReadDataStream(io.BytesIO(stream.view(17, 17 + length))))
    except Exception as exc:
        raise BagCorruptError(path, f'the header record is damaged ({exc})') from exc
    if header.profile != MCAP_PROFILE:
        raise BagCorruptError(path, f'MCAP profile is {header.profile!r}, not '
                                    f'{MCAP_PROFILE!r}', hint='not a ROS 2 bag file')
    in_chunks = 0
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        start, size = index.chunk_start_offset, index.chunk_length
        try:
            if start + size > stream.size or size < 9:
                raise ValueError('its index points past the end of the file')
            opcode, length = struct.unpack('<BQ', stream.view(start, start + 9))
            if opcode != 0x06 or length + 9 != size:
                raise ValueError('no chunk record where its index points')
            chunk = Chunk.read(ReadDataStream(io.BytesIO(stream.view(start + 9, start + size))))
            records = breakup_chunk(chunk, validate_crc=True)
        except Exception as exc:
            raise BagCorruptError(path, f'the chunk at byte {start} is damaged '
                                        f'({type(exc).__name__}: {exc})') from exc
        in_chunks += sum(isinstance(r, Message) for r in records)
    stats = summary.statistics
    if summary.chunk_indexes and stats is not None and in_chunks != stats.message_count:
        raise BagCorruptError(path, f'the chunks hold {in_chunks} messages, the summary '
                                    f'statistics say {stats.message_count}')
    if not summary.chunk_indexes and stats is not None:
        # An unchunked file keeps its messages in the data section itself: counted by one pass
        # over its records (bounded by the file's size), never taken from the statistics alone.
        held = _unchunked_message_count(path)
        if held != stats.message_count:
            raise BagCorruptError(path, f'the file holds {held} messages, the summary statistics say '
                                        f'{stats.message_count}')


def _unchunked_message_count(path: str) -> int:
    """Message records of a file's data section, read as a stream (records outside chunks)."""
    from mcap.records import DataEnd
    from mcap.stream_reader import StreamReader

    count = 0
    try:
        with open(path, 'rb') as handle:
            reader = StreamReader(handle, skip_magic=False, emit_chunks=True, record_size_limit=os.path.getsize(path))
            for record in reader.records:
                if isinstance(record, Message):
                    count += 1
                elif isinstance(record, (DataEnd, Chunk)):
                    break  # the summary follows DataEnd; chunked messages are counted by their index
    except Exception as exc:
        raise BagCorruptError(path, f'the data section is damaged ({type(exc).__name__}: {exc})') from exc
    return count


def topic_from_channel(channel, schema, count: int) -> TopicInfo:
    try:
        qos = parse_qos_yaml(channel.metadata.get('offered_qos_profiles', ''))
    except Exception:
        qos = []
    return TopicInfo(name=channel.topic, type=schema.name if schema else '',
                      serialization_format=channel.message_encoding,
                      offered_qos_profiles=qos,
                      type_description_hash=channel.metadata.get('topic_type_hash', ''),
                      message_count=count)

