"""recover_bag: salvage what a killed writer left into valid files.

Salvage keeps only records that parse within their own length, chunks whose
CRC holds, and no bare Message records in a chunked file (after a damaged
length, garbage could parse as one); the damaged file is kept as
``*.damaged`` and ``metadata.yaml`` is regenerated.
"""

from __future__ import annotations

import dataclasses
import io
import os
import re
import struct
from typing import Any, Dict, Iterable, List, Optional, Tuple

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from .errors import BagCorruptError, BagError, BagWriteError
from .files import MappedFile, check_footer, mcap_files_in, summarize_file, topic_from_channel
from .layout import DEFAULT_CHUNK_SIZE, LIBRARY, MCAP_MAGIC, MCAP_PROFILE, METADATA_FILENAME, ROSBAG2_METADATA_NAME
from .metadata import (FileInfo, bag_metadata_node, check_in_folder, listed_files, read_metadata_yaml,
                       remove_quietly, write_metadata_yaml)
from .metadata_yaml import dump_yaml
from .reader import iter_file

@dataclasses.dataclass
class RecoveryResult:
    """What :func:`recover_bag` did; usable as a path (``os.fspath``) to the repaired bag."""

    path: str
    message_count: int            # messages in the bag after recovery
    salvaged_messages: int        # of those, messages taken out of damaged files
    rebuilt_files: List[str]      # files rewritten (the originals kept as *.damaged)
    problems: List[str]           # what was lost, one line per damaged spot

    def __fspath__(self):
        return self.path


_KNOWN_OPCODES = set(range(0x01, 0x10))


def _salvage(path: str):
    """Every complete, intact record of an MCAP file, in file order.

    Returns (header, events, problems); events are ('schema'|'channel'|'message'|
    'metadata'|'attachment', record)."""

    stream = MappedFile(path)
    problems: List[str] = []
    events: List[Tuple[str, Any]] = []
    try:
        if stream.size < len(MCAP_MAGIC) or stream.view(0, len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagCorruptError(path, 'not an MCAP file (no MCAP magic at the start)',
                                  hint='nothing can be salvaged from it')
        size, pos = stream.size, len(MCAP_MAGIC)
        header = None
        channels = set()
        finished = False
        chunked = False
        spare_schemas, spare_channels = _summary_definitions(stream)

        def known(channel_id, extra=()):
            """Is the channel defined; if only the summary defines it, emit that."""
            if channel_id in channels or channel_id in extra:
                return True
            channel = spare_channels.get(channel_id)
            if channel is None:
                return False
            schema = spare_schemas.get(channel.schema_id)
            if schema is not None:
                events.append(('schema', schema))
            events.append(('channel', channel))
            channels.add(channel_id)
            return True
        while pos + 9 <= size:
            head = stream.view(pos, pos + 9)
            opcode, length = head[0], struct.unpack('<Q', head[1:9])[0]
            end = pos + 9 + length
            if opcode not in _KNOWN_OPCODES and opcode < 0x80:
                problems.append(f'unknown record type 0x{opcode:02x} at byte {pos}: the record '
                                f'framing is lost, the {size - pos} bytes from there are dropped')
                break
            if end > size:
                problems.append(f'{_opcode_name(opcode)} record at byte {pos} is cut off '
                                f'({size - pos - 9} of {length} bytes present)')
                break
            body = ReadDataStream(io.BytesIO(stream.view(pos + 9, end)))
            try:
                if opcode == Opcode.HEADER:
                    header = Header.read(body)
                elif opcode == Opcode.SCHEMA:
                    events.append(('schema', Schema.read(body)))
                elif opcode == Opcode.CHANNEL:
                    channel = Channel.read(body)
                    channels.add(channel.id)
                    events.append(('channel', channel))
                elif opcode == Opcode.MESSAGE:
                    message = Message.read(body, length)
                    if chunked:
                        # writers that chunk put every message in a chunk (where a CRC
                        # guards it); a bare one here is most likely misframed garbage
                        problems.append(f'bare message record at byte {pos} in a chunked '
                                        'file dropped')
                    elif known(message.channel_id):
                        events.append(('message', message))
                    else:
                        problems.append(f'message at byte {pos} has unknown channel '
                                        f'{message.channel_id}')
                elif opcode == Opcode.CHUNK:
                    chunked = True
                    chunk = Chunk.read(body)
                    expected = length - (8 + 8 + 8 + 4 + 4 + len(chunk.compression.encode())
                                         + 8)
                    if len(chunk.data) != expected:
                        raise ValueError('chunk data length does not match its record length')
                    records = breakup_chunk(chunk, validate_crc=True)
                    chunk_events, chunk_channels = [], set()
                    for record in records:
                        if isinstance(record, Schema):
                            chunk_events.append(('schema', record))
                        elif isinstance(record, Channel):
                            chunk_channels.add(record.id)
                            chunk_events.append(('channel', record))
                        elif isinstance(record, Message):
                            if record.channel_id not in channels | chunk_channels and \
                                    record.channel_id not in spare_channels:
                                raise ValueError(f'message on unknown channel '
                                                 f'{record.channel_id}')
                            chunk_events.append(('message', record))
                    for kind, record in chunk_events:
                        if kind == 'message':
                            known(record.channel_id, chunk_channels)
                        elif kind == 'channel':
                            channels.add(record.id)
                        events.append((kind, record))
                elif opcode == Opcode.METADATA:
                    events.append(('metadata', Metadata.read(body)))
                elif opcode == Opcode.ATTACHMENT:
                    events.append(('attachment', Attachment.read(body)))
                elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
                    finished = True
                    break
                # message indexes, chunk indexes, statistics ...: rebuilt by the new writer
            except Exception as exc:
                problems.append(f'{_opcode_name(opcode)} record at byte {pos} is damaged and '
                                f'dropped ({type(exc).__name__}: {exc})')
            pos = end
        if not finished and pos + 9 > size and pos < size:
            problems.append(f'{size - pos} trailing bytes at byte {pos} are not a complete '
                            'record')
        if not finished and not problems:
            problems.append('the data section ends without a DataEnd record '
                            '(the writer did not close the file)')
        if header is None:
            header = Header(profile=MCAP_PROFILE, library=LIBRARY)
            problems.append('no readable header record; profile ros2 assumed')
        return header, events, problems
    finally:
        stream.close()


def _summary_definitions(stream: MappedFile):
    """Schemas and channels of the summary section, if it is readable (else empty)."""
    try:
        if stream.view(stream.size - 8, stream.size) != MCAP_MAGIC:
            return {}, {}
        check_footer(stream, '')
        summary = SeekingReader(stream).get_summary()
        if summary is None:
            return {}, {}
        return dict(summary.schemas), dict(summary.channels)
    except Exception:
        return {}, {}
    finally:
        stream.seek(0)


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f'0x{opcode:02x}'


def _info_from_events(name: str, events) -> FileInfo:
    info = FileInfo(path=name)
    schemas, channels, counts = {}, {}, {}
    for kind, record in events:
        if kind == 'schema':
            schemas[record.id] = record
        elif kind == 'channel':
            channels.setdefault(record.id, record)
        elif kind == 'message':
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            info.message_count += 1
            info.start_ns = min(info.start_ns, record.log_time)
            info.end_ns = max(info.end_ns, record.log_time)
    for channel in channels.values():
        info.topics.append(topic_from_channel(channel, schemas.get(channel.schema_id),
                                               counts.get(channel.id, 0)))
    return info


def _write_salvaged(path: str, header, events, bag_metadata: Optional[dict]):

    with open(path, 'xb') as f:
        writer = Writer(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.NONE)
        writer.start(profile=header.profile, library=header.library)
        schema_ids, channel_ids = {0: 0}, {}
        for kind, record in events:
            if kind == 'schema':
                if record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(
                        name=record.name, encoding=record.encoding, data=record.data)
            elif kind == 'channel':
                if record.id not in channel_ids:
                    channel_ids[record.id] = writer.register_channel(
                        topic=record.topic, message_encoding=record.message_encoding,
                        schema_id=schema_ids.get(record.schema_id, 0),
                        metadata=dict(record.metadata))
            elif kind == 'message':
                writer.add_message(channel_id=channel_ids[record.channel_id],
                                   log_time=record.log_time, data=record.data,
                                   publish_time=record.publish_time, sequence=record.sequence)
            elif kind == 'metadata':
                if record.name != ROSBAG2_METADATA_NAME:
                    writer.add_metadata(record.name, dict(record.metadata))
            elif kind == 'attachment':
                writer.add_attachment(create_time=record.create_time,
                                      log_time=record.log_time, name=record.name,
                                      media_type=record.media_type, data=record.data)
        if bag_metadata is not None:
            writer.add_metadata(ROSBAG2_METADATA_NAME,
                                {'serialized_metadata': dump_yaml(bag_metadata)})
        writer.finish()
        f.flush()
        os.fsync(f.fileno())


def _file_is_sound(path: str) -> bool:
    try:
        for _ in iter_file(path, None, 'raw'):
            pass
        summarize_file(path)
        return True
    except BagCorruptError:
        return False


def salvageable_message_count(path) -> int:
    """The messages :func:`recover_bag` would keep of one .mcap file, counted without writing anything
    (a full disk has no room for the rebuilt file): a sound file's count, else its intact records'."""
    path = os.fspath(path)
    if _file_is_sound(path):
        return summarize_file(path).message_count
    try:
        _, events, _ = _salvage(path)
    except BagCorruptError:
        return 0
    return sum(1 for kind, _ in events if kind == 'message')


def recover_bag(path, keep_damaged: bool = True) -> RecoveryResult:
    """Repair a bag folder (or one .mcap file) whose writer died.

    Each file that does not read cleanly (no footer/summary, damaged chunks) is
    rebuilt from its complete, intact records (schemas, channels, messages of
    whole chunks whose CRC holds, metadata, attachments); the original is kept as
    ``<file>.damaged`` unless ``keep_damaged`` is false. ``metadata.yaml`` of the
    bag folder is regenerated from all files. Returns a :class:`RecoveryResult`.
    """
    path = os.path.abspath(os.fspath(path))
    if os.path.isdir(path):
        folder = path
        meta, listed = None, []
        try:
            meta = read_metadata_yaml(folder)
            listed = listed_files(folder, meta) if meta is not None else []
        except BagCorruptError as exc:
            if not exc.recoverable:
                raise   # an entry that leads out of the folder: nothing is touched
            # a half-written metadata.yaml is what recovery regenerates
        files = [p for p in listed if os.path.isfile(p)]
        files += [p for p in check_in_folder(folder, mcap_files_in(folder))
                  if p not in files]
        if not files:
            raise BagError(f'{folder}: not a bag: no .mcap files to recover')
    elif os.path.isfile(path):
        parent = os.path.dirname(path)
        name = os.path.basename(parent)
        in_bag = (os.path.isfile(os.path.join(parent, METADATA_FILENAME))
                  or re.fullmatch(re.escape(name) + r'_\d+\.mcap', os.path.basename(path)))
        if in_bag:
            return recover_bag(parent, keep_damaged=keep_damaged)
        folder, meta, files = None, None, [path]
    else:
        raise FileNotFoundError(f'no bag at {path}')

    infos: List[FileInfo] = []
    salvaged: Dict[str, Tuple[Any, list]] = {}
    problems: List[str] = []
    for file_path in files:
        if _file_is_sound(file_path):
            infos.append(summarize_file(file_path))
            continue
        header, events, file_problems = _salvage(file_path)
        salvaged[file_path] = (header, events)
        problems += [f'{os.path.basename(file_path)}: {p}' for p in file_problems]
        infos.append(_info_from_events(os.path.basename(file_path), events))

    custom = (meta or {}).get('custom_data')
    custom = {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}
    distro = (meta or {}).get('ros_distro')
    distro = distro if isinstance(distro, str) else os.environ.get('ROS_DISTRO', '')
    node = bag_metadata_node(infos, custom, distro) if folder else None
    for file_path, (header, events) in salvaged.items():
        tmp = file_path + '.recovering'
        if os.path.exists(tmp):
            os.remove(tmp)
        try:
            _write_salvaged(tmp, header, events, node)
        except OSError as exc:
            # the damaged original is untouched until the new file is complete
            remove_quietly(tmp)
            raise BagWriteError(tmp, exc, f'cannot write the rebuilt copy of '
                                          f'{os.path.basename(file_path)}',
                                hint='the damaged file is untouched; fix the cause and '
                                     'recover again') from exc
        if keep_damaged:
            damaged = file_path + '.damaged'
            n = 1
            while os.path.exists(damaged):
                damaged = f'{file_path}.damaged{n}'
                n += 1
            os.replace(file_path, damaged)
        os.replace(tmp, file_path)
    if folder:
        write_metadata_yaml(folder, node)
    return RecoveryResult(
        path=folder or path,
        message_count=sum(i.message_count for i in infos),
        salvaged_messages=sum(sum(1 for k, _ in ev if k == 'message')
                              for _h, ev in salvaged.values()),
        rebuilt_files=list(salvaged),
        problems=problems)



def drop_topics(path, topics: Iterable[str]) -> int:
    """Remove every message on ``topics`` from a closed (or recovered) bag folder; returns how many.

    Each file holding such messages is rewritten (the others are untouched),
    each replaced atomically once its new copy is complete, and
    ``metadata.yaml`` regenerated. What a resumed writer writes again in full
    (a run's iterations, its best trajectory) is dropped this way first, so
    the bag holds it once."""
    topics = set(topics)
    folder = os.path.abspath(os.fspath(path))
    if not os.path.isdir(folder):
        raise BagError(f'{folder}: not a bag folder')
    meta = read_metadata_yaml(folder)
    files = listed_files(folder, meta) if meta is not None else []
    files += [p for p in check_in_folder(folder, mcap_files_in(folder)) if p not in files]
    infos = [summarize_file(p) for p in files]   # raises for a file that needs recover_bag first
    rewrite = {}
    for index, (file_path, info) in enumerate(zip(files, infos)):
        if not any(t.name in topics and t.message_count for t in info.topics):
            continue
        header, events, _problems = _salvage(file_path)
        dropped = {r.id for kind, r in events if kind == 'channel' and r.topic in topics}
        kept = [(kind, r) for kind, r in events
                if not (kind == 'message' and r.channel_id in dropped)]
        rewrite[file_path] = (header, kept)
        infos[index] = _info_from_events(info.path, kept)
    if not rewrite:
        return 0
    custom = (meta or {}).get('custom_data')
    custom = {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}
    distro = (meta or {}).get('ros_distro')
    node = bag_metadata_node(infos, custom, distro if isinstance(distro, str) else '')
    before = sum(summarize_file(p).message_count for p in rewrite)
    for file_path, (header, kept) in rewrite.items():
        tmp = file_path + '.rewriting'
        remove_quietly(tmp)
        try:
            _write_salvaged(tmp, header, kept, node)
        except OSError as exc:
            remove_quietly(tmp)
            raise BagWriteError(tmp, exc, f'cannot rewrite {os.path.basename(file_path)}',
                                hint='the bag is untouched') from exc
    after = 0
    for file_path in rewrite:
        os.replace(file_path + '.rewriting', file_path)
        after += summarize_file(file_path).message_count
    write_metadata_yaml(folder, node)
    return before - after
