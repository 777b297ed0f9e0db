"""read_bag: the messages of a bag, in time order, through mcap's reader and mcap_ros2's decoder."""

from __future__ import annotations

import heapq
from typing import Any, Dict, Iterable, Iterator, NamedTuple, Optional

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from .definitions import message_class
from .errors import BagCorruptError, BagError
from .files import MappedFile, bag_files, check_file_ends, check_footer
from .layout import MCAP_PROFILE, MESSAGE_ENCODING

class BagMessage(NamedTuple):
    """One message read back: unpacks as ``topic, type_name, time_ns, message``."""

    topic: str
    type_name: str
    time_ns: int
    message: Any


def iter_file(path: str, topics, decode: str) -> Iterator[BagMessage]:

    stream = MappedFile(path)
    try:
        check_file_ends(stream, path)
        check_footer(stream, path)
        factory = DecoderFactory()
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[factory])
        try:
            header = reader.get_header()
            summary = reader.get_summary()
        except Exception as exc:
            raise BagCorruptError(path, f'the header or summary section is unreadable '
                                        f'({type(exc).__name__}: {exc})') from exc
        if header.profile != MCAP_PROFILE:
            raise BagCorruptError(path, f'MCAP profile is {header.profile!r}, not '
                                        f'{MCAP_PROFILE!r}', hint='not a ROS 2 bag file')
        if summary is not None:
            for index in summary.chunk_indexes:
                if index.chunk_start_offset + index.chunk_length > stream.size:
                    raise BagCorruptError(path, f'the chunk index points past the end of the '
                                                f'file (chunk at byte {index.chunk_start_offset})')
        decoders: Dict[int, Any] = {}
        classes: Dict[str, type] = {}
        messages = reader.iter_messages(topics=topics, log_time_order=True)
        while True:
            try:
                schema, channel, message = next(messages)
            except StopIteration:
                return
            except BagError:
                raise
            except Exception as exc:
                raise BagCorruptError(path, f'a chunk in the data section is damaged '
                                            f'({type(exc).__name__}: {exc})') from exc
            type_name = schema.name if schema is not None else ''
            where = f'message on {channel.topic} at {message.log_time} ns'
            if channel.message_encoding != MESSAGE_ENCODING:
                raise BagCorruptError(path, f'{where} has encoding '
                                            f'{channel.message_encoding!r}, not cdr',
                                      hint='not a ROS 2 bag file')
            try:
                if decode == 'raw':
                    value = message.data
                elif decode == 'ros':
                    from rclpy.serialization import deserialize_message
                    cls = classes.get(type_name)
                    if cls is None:
                        cls = classes[type_name] = message_class(type_name)
                    value = deserialize_message(message.data, cls)
                else:
                    decoder = decoders.get(channel.id)
                    if decoder is None:
                        decoder = factory.decoder_for(channel.message_encoding, schema)
                        if decoder is None:
                            raise ValueError(f'no ros2msg schema to decode {type_name!r}')
                        decoders[channel.id] = decoder
                    value = decoder(message.data)
            except Exception as exc:
                raise BagCorruptError(path, f'{where} does not decode as {type_name} '
                                            f'({type(exc).__name__}: {exc})') from exc
            yield BagMessage(channel.topic, type_name, message.log_time, value)
    finally:
        stream.close()


def read_bag(path, topics: Optional[Iterable[str]] = None,
             decode: str = 'dynamic') -> Iterator[BagMessage]:
    """Messages of a bag folder (all its files) or of one .mcap file, in time order.

    Yields :class:`BagMessage` ``(topic, type_name, time_ns, message)``; ``message``
    is decoded by ``mcap_ros2`` (``decode='dynamic'``, attribute access like the ROS
    type), deserialised into the generated ROS class (``'ros'``, needs rclpy), or
    the CDR bytes (``'raw'``). A damaged file raises :class:`BagCorruptError`
    (:class:`BagTruncatedError` when its footer is missing) naming the file.
    """
    if decode not in ('dynamic', 'ros', 'raw'):
        raise ValueError("decode must be 'dynamic', 'ros' or 'raw'")
    if isinstance(topics, str):
        topics = [topics]
    topics = list(topics) if topics is not None else None
    _folder, files = bag_files(path)
    if len(files) == 1:
        return iter_file(files[0], topics, decode)
    return heapq.merge(*[iter_file(f, topics, decode) for f in files],
                       key=lambda m: m.time_ns)

