"""BagWriter: writes a rosbag2 Jazzy MCAP bag folder from plain Python (no rosbag2 install).

Chunked MCAP (mcap's Writer: message indexes, chunk indexes, statistics,
summary offsets, as rosbag2_storage_mcap keeps libmcap's defaults), one
schema per type with the full definition text, one channel per topic with
``offered_qos_profiles`` and ``topic_type_hash`` metadata, a ``rosbag2``
metadata record and ``metadata.yaml`` on close. Files are named
``<folder name>_<i>.mcap``; a resumed bag adds the next index, as a rosbag2
split does.

Crash safety: every ``flush_period_s`` seconds (a background thread, so an
idle writer flushes too) and/or every ``flush_every`` messages the current
chunk is closed, flushed and fsynced, so a killed process leaves a file
whose data section is complete up to the last flush, for ``recover_bag``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import threading
import time
import weakref
from typing import Any, Dict, List, Optional

import mcap
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic

from .cdr import serialize_cdr
from .definitions import message_definition, message_type_name, type_description_hash
from .errors import BagError, BagTruncatedError, BagWriteError
from .files import MappedFile, check_file_ends, file_index, mcap_files_in, summarize_file
from .layout import DEFAULT_CHUNK_SIZE, LIBRARY, MCAP_PROFILE, MESSAGE_ENCODING, NO_START_NS, ROSBAG2_METADATA_NAME
from .metadata import (FileInfo, TopicInfo, bag_metadata_node, check_in_folder, fsync_dir, listed_files,
                       read_metadata_yaml, write_metadata_yaml)
from .metadata_yaml import dump_yaml
from .qos import QosProfile, qos_profiles_to_yaml

@dataclasses.dataclass
class _Topic:
    name: str
    type_name: str
    channel_id: int
    cls: Optional[type]
    schema_text: str
    schema_encoding: str
    qos: List[QosProfile]
    type_hash: str
    count: int = 0
    dynamic_encoder: Any = None


class BagWriter:
    """Writes one run bag (a rosbag2 Jazzy MCAP bag folder). Thread-safe.

    ``folder`` is created; it must not exist or be empty, unless ``resume`` is
    true: then a further file ``<name>_<i>.mcap`` is added to the bag already
    there (its files must be closed or recovered) and ``metadata.yaml`` covers
    all files when this writer closes.

    Flushing (closing the current chunk, flush, fsync): every
    ``flush_period_s`` seconds (checked on each write and by a background
    thread; ``None``/0 turns it off) and every ``flush_every`` messages (if
    given), plus on :meth:`flush` and :meth:`close`.
    """

    def __init__(self, folder, flush_period_s: Optional[float] = 1.0,
                 flush_every: Optional[int] = None, *, resume: bool = False,
                 fsync: bool = True, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: Optional[str] = None,
                 custom_data: Optional[Dict[str, str]] = None,
                 ros_distro: Optional[str] = None, background_flush: bool = True):

        self.folder = os.path.abspath(os.fspath(folder))
        self.name = os.path.basename(self.folder.rstrip(os.sep))
        if not self.name:
            raise ValueError(f'{folder!r} is not a usable bag folder name')
        self._flush_period = float(flush_period_s) if flush_period_s else None
        self._flush_every = int(flush_every) if flush_every else None
        self._fsync = fsync
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._ros_distro = os.environ.get('ROS_DISTRO', '') if ros_distro is None else ros_distro
        self._previous: List[str] = []
        self._previous_infos: List[FileInfo] = []

        if os.path.isdir(self.folder) and os.listdir(self.folder):
            if not resume:
                raise FileExistsError(f'bag folder {self.folder} exists and is not empty '
                                      '(pass resume=True to add a file to that bag)')
            self._previous = self._existing_files()
            self._previous_infos = [summarize_file(p) for p in self._previous]
            old = (read_metadata_yaml(self.folder) or {}).get('custom_data')
            old = old if isinstance(old, dict) else {}
            self._custom_data = {**{str(k): str(v) for k, v in old.items()},
                                 **self._custom_data}
        self._failed: Optional[OSError] = None
        try:
            os.makedirs(self.folder, exist_ok=True)
        except FileExistsError:
            raise   # a file where the folder should be: not a write failure
        except OSError as exc:
            raise BagWriteError(self.folder, exc, 'cannot create the bag folder') from exc

        index = 1 + max((file_index(os.path.basename(p))[0] for p in self._previous),
                        default=-1)
        self.file_name = f'{self.name}_{index}.mcap'
        self.file_path = os.path.join(self.folder, self.file_name)
        if os.path.exists(self.file_path):
            raise FileExistsError(f'{self.file_path} already exists')

        compressions = {None: CompressionType.NONE, 'none': CompressionType.NONE,
                        'lz4': CompressionType.LZ4, 'zstd': CompressionType.ZSTD}
        if compression not in compressions:
            raise ValueError(f'compression must be one of {sorted(map(str, compressions))}')

        self._lock = threading.RLock()
        try:
            self._file = open(self.file_path, 'xb')
        except FileExistsError:
            raise   # another writer took the name since the check above
        except OSError as exc:
            raise BagWriteError(self.file_path, exc, 'cannot create') from exc
        try:
            self._writer = Writer(self._file, chunk_size=int(chunk_size),
                                  compression=compressions[compression])
            self._writer.start(profile=MCAP_PROFILE,
                               library=f'{LIBRARY}; mcap-python {mcap.__version__}')
            self._writer.flush()
            if fsync:
                os.fsync(self._file.fileno())
                fsync_dir(self.folder)
        except Exception as exc:
            try:
                self._file.close()
            except OSError:
                pass   # the error that matters is the one being raised
            if isinstance(exc, OSError):
                raise BagWriteError(self.file_path, exc) from exc
            raise
        self._topics: Dict[str, _Topic] = {}
        self._schemas: Dict[str, int] = {}
        self._count = 0
        self._flushed = 0
        self._start_ns = NO_START_NS
        self._end_ns = 0
        self._pending = 0
        self._last_flush = time.monotonic()
        self._flushed = self._count
        self._closed = False
        self._stop = threading.Event()
        self._thread = None
        if background_flush and self._flush_period:
            self._thread = threading.Thread(
                target=_flush_loop, args=(weakref.ref(self), self._stop, self._flush_period),
                name=f'BagWriter-flush-{self.name}', daemon=True)
            self._thread.start()

    def _existing_files(self) -> List[str]:
        meta = read_metadata_yaml(self.folder)
        files = listed_files(self.folder, meta) if meta is not None else []
        listed = set(files)
        files += [p for p in check_in_folder(self.folder, mcap_files_in(self.folder))
                  if p not in listed]
        for path in files:
            stream = MappedFile(path)
            try:
                check_file_ends(stream, path)
            except BagTruncatedError as exc:
                raise BagTruncatedError(
                    path, exc.problem,
                    hint=f'run recover_bag({self.folder!r}) before resuming this bag') from None
            finally:
                stream.close()
        return files

    # -- topics ------------------------------------------------------------------

    def add_topic(self, topic: str, msg_type, qos=None) -> None:
        """Declare a topic of type ``msg_type`` (class, instance or ``pkg/msg/Type``).

        ``qos``: a :class:`QosProfile`, dict, ``rclpy.qos.QoSProfile`` or a list of
        them (the offered profiles); default :data:`DEFAULT_QOS`. Declaring a topic
        again with the same type is a no-op.
        """
        if not isinstance(topic, str) or not topic.startswith('/') or len(topic) < 2:
            raise ValueError(f'topic {topic!r}: bag topics are fully qualified names '
                             'such as /optimiser/progress')
        type_name = message_type_name(msg_type)
        cls = None
        if not isinstance(msg_type, str):
            cls = msg_type if isinstance(msg_type, type) else type(msg_type)
        profiles = qos if isinstance(qos, (list, tuple)) else [qos]
        profiles = [QosProfile.from_any(p) for p in profiles]
        with self._lock:
            self._check_open()
            existing = self._topics.get(topic)
            if existing is not None:
                if existing.type_name != type_name:
                    raise TypeError(f'topic {topic} already has type {existing.type_name}, '
                                    f'not {type_name}')
                if existing.cls is None and cls is not None:
                    existing.cls = cls
                return
            encoding, text = message_definition(type_name)
            type_hash = type_description_hash(type_name)
            with self._writing():
                schema_id = self._schemas.get(type_name)
                if schema_id is None:
                    schema_id = self._writer.register_schema(
                        name=type_name, encoding=encoding, data=text.encode('utf-8'))
                    self._schemas[type_name] = schema_id
                channel_id = self._writer.register_channel(
                    topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
                    metadata={'offered_qos_profiles': qos_profiles_to_yaml(profiles),
                              'topic_type_hash': type_hash})
            self._topics[topic] = _Topic(topic, type_name, channel_id, cls, text, encoding,
                                         profiles, type_hash)

    # -- writing -----------------------------------------------------------------

    def write(self, topic: str, msg, time_ns: Optional[int] = None,
              publish_time_ns: Optional[int] = None) -> None:
        """Record ``msg`` on ``topic`` at ``time_ns`` (default: now, ns since the epoch).

        ``msg``: a generated ROS 2 message (the topic is declared on first use),
        a dict / namespace with the type's fields (declare the topic first), or
        ``bytes`` already in CDR.
        """
        entry = self._topics.get(topic)
        if entry is None:
            if isinstance(msg, (bytes, bytearray, memoryview, dict)) or not hasattr(
                    type(msg), 'SLOT_TYPES'):
                raise KeyError(f'topic {topic} is not declared: call add_topic() first')
            self.add_topic(topic, type(msg))
            entry = self._topics[topic]
        self._append(entry, self._encode(entry, msg), time_ns, publish_time_ns)

    def write_raw(self, topic: str, data: bytes, time_ns: int,
                  publish_time_ns: Optional[int] = None) -> None:
        """Record serialized bytes as they came off the wire (a ``raw=True`` subscription's).

        The recorder's hot path: no decoding, no re-encoding; only the CDR
        encapsulation header is checked. ``topic`` must have been declared."""
        entry = self._topics.get(topic)
        if entry is None:
            raise KeyError(f'topic {topic} is not declared: call add_topic() first')
        if len(data) < 4 or data[1] not in (0, 1) or data[0] != 0:
            raise ValueError(f'{topic}: raw message bytes must start with a CDR encapsulation header')
        self._append(entry, data, time_ns, publish_time_ns)

    def _append(self, entry: '_Topic', data: bytes, time_ns: Optional[int],
                publish_time_ns: Optional[int]) -> None:
        time_ns = time.time_ns() if time_ns is None else int(time_ns)
        if time_ns < 0:
            raise ValueError(f'time_ns must be >= 0, not {time_ns}')
        publish_ns = time_ns if publish_time_ns is None else int(publish_time_ns)
        with self._lock:
            self._check_open()
            with self._writing():
                self._writer.add_message(channel_id=entry.channel_id, log_time=time_ns,
                                         data=data, publish_time=publish_ns, sequence=0)
            entry.count += 1
            self._count += 1
            if time_ns < self._start_ns:
                self._start_ns = time_ns
            if time_ns > self._end_ns:
                self._end_ns = time_ns
            self._pending += 1
            if ((self._flush_every and self._pending >= self._flush_every)
                    or (self._flush_period
                        and time.monotonic() - self._last_flush >= self._flush_period)):
                self._flush_locked()

    def _encode(self, entry: _Topic, msg) -> bytes:
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
            if data[:2] not in (b'\x00\x01', b'\x00\x00') or len(data) < 4:
                raise ValueError('raw message bytes must start with a CDR encapsulation header')
            return data
        if hasattr(type(msg), 'SLOT_TYPES'):
            name = message_type_name(msg)
            if name != entry.type_name:
                raise TypeError(f'topic {entry.name} has type {entry.type_name}, got {name}')
            return serialize_cdr(msg)
        if entry.dynamic_encoder is None:
            if entry.schema_encoding != 'ros2msg':
                raise TypeError(f'{entry.type_name}: no .msg definition, so plain '
                                'objects cannot be encoded; pass a ROS message')
            entry.dynamic_encoder = serialize_dynamic(entry.type_name, entry.schema_text)[
                entry.type_name]
        return entry.dynamic_encoder(msg)

    # -- flushing / closing ------------------------------------------------------------

    def flush(self) -> None:
        """Write the open chunk and its indexes, flush and fsync: all that was written
        so far survives a SIGKILL (and, with fsync, a power loss)."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    def _flush_locked(self):
        with self._writing():
            self._writer.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        self._pending = 0
        self._last_flush = time.monotonic()
        self._flushed = self._count

    @contextlib.contextmanager
    def _writing(self):
        """Turn an OSError into a BagWriteError and stop all further writing: after a
        failed write the file ends in a partial record, and anything appended (a
        footer above all) would make it look whole. recover_bag keeps what was
        complete before the failure."""
        if self._failed is not None:
            raise BagWriteError(self.file_path, self._failed, 'an earlier write failed',
                                hint=self._recover_hint())
        try:
            yield
        except OSError as exc:
            self._failed = exc
            raise BagWriteError(self.file_path, exc, hint=self._recover_hint()) from exc

    def _recover_hint(self):
        return (f'what was flushed before is kept; fix the cause, then '
                f'recover_bag({self.folder!r}) salvages it')

    def _periodic_flush(self):
        with self._lock:
            if (not self._closed and self._pending and self._failed is None
                    and time.monotonic() - self._last_flush >= self._flush_period * 0.999):
                self._flush_locked()

    def _check_open(self):
        if self._closed:
            raise BagError(f'bag {self.folder} is closed')

    def _file_info(self) -> FileInfo:
        info = FileInfo(path=self.file_name, message_count=self._count)
        if self._count:
            info.start_ns, info.end_ns = self._start_ns, self._end_ns
        for entry in self._topics.values():
            info.topics.append(TopicInfo(
                name=entry.name, type=entry.type_name, serialization_format=MESSAGE_ENCODING,
                offered_qos_profiles=[q.to_node() for q in entry.qos],
                type_description_hash=entry.type_hash, message_count=entry.count))
        return info

    def close(self) -> None:
        """Finish the file (summary, footer), then write ``metadata.yaml``. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            # after a failed write (already raised) the file is left as a killed writer
            # leaves it, for recover_bag: no footer, no metadata.yaml
            failed_before = self._failed is not None
            try:
                if not failed_before:
                    files = self._previous_infos + [self._file_info()]
                    node = bag_metadata_node(files, self._custom_data, self._ros_distro)
                    with self._writing():
                        self._writer.add_metadata(ROSBAG2_METADATA_NAME,
                                                  {'serialized_metadata': dump_yaml(node)})
                        self._writer.finish()
                        self._file.flush()
                        if self._fsync:
                            os.fsync(self._file.fileno())
            finally:
                try:
                    self._file.close()
                except OSError as exc:
                    if self._failed is None:
                        self._failed = exc
                        raise BagWriteError(self.file_path, exc,
                                            hint=self._recover_hint()) from exc
            if not failed_before:
                write_metadata_yaml(self.folder, node, fsync=self._fsync)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    @property
    def message_count(self) -> int:
        return self._count

    @property
    def flushed_message_count(self) -> int:
        """Messages of this writer's file on disk as of its last good flush: at least what ``recover_bag`` keeps after a
        write fails (chunks that fill up between flushes reach the file too; ``salvageable_message_count`` counts them)."""
        return self._flushed

    @property
    def failure(self) -> Optional[OSError]:
        """The OSError that stopped the writing (None while it writes)."""
        return self._failed

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False


def _flush_loop(ref, stop: threading.Event, period: float):
    while not stop.wait(period):
        writer = ref()
        if writer is None:
            return
        try:
            writer._periodic_flush()
        except Exception:
            return  # the writer's own calls report errors
        finally:
            del writer

