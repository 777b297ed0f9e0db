"""Exact CDR bytes of generated ROS 2 message objects (what Fast-CDR writes).

XCDR1, little endian, header ``00 01 00 00``, alignment relative to the end of
the header, zeroed padding, no trailing bytes; an empty message carries
rosidl's one ``uint8``. Encoders are built once per class from ``SLOT_TYPES``.
"""

from __future__ import annotations

import struct
import sys
import threading
from typing import Any, Dict, Optional

from .definitions import message_type_name

# Hand-written: rclpy's serialize_message pads to an estimated size with uninitialised bytes, and
# mcap_ros2's encoder refuses the numpy arrays rclpy messages hold and truncates over-long sequences.
_LITTLE = sys.byteorder == 'little'
# rosidl_parser BasicType typename -> (struct code, size, array.array typecode, numpy dtype); a
# boolean has no array typecode: each item goes through the 0/1 coercion.
_BASIC = {
    'boolean': ('B', 1, None, '|u1'),
    'octet': ('B', 1, 'B', '|u1'),
    'char': ('B', 1, 'B', '|u1'),
    'uint8': ('B', 1, 'B', '|u1'),
    'int8': ('b', 1, 'b', '|i1'),
    'uint16': ('H', 2, 'H', '<u2'),
    'int16': ('h', 2, 'h', '<i2'),
    'uint32': ('I', 4, 'I', '<u4'),
    'int32': ('i', 4, 'i', '<i4'),
    'uint64': ('Q', 8, 'Q', '<u8'),
    'int64': ('q', 8, 'q', '<i8'),
    'float': ('f', 4, 'f', '<f4'),
    'double': ('d', 8, 'd', '<f8'),
}
_CDR_HEADER = b'\x00\x01\x00\x00'  # CDR_LE, options 0


def _align(buf: bytearray, size: int):
    pad = -(len(buf) - 4) % size
    if pad:
        buf.extend(b'\x00' * pad)


def _coerce_basic(typename: str):
    if typename == 'boolean':
        return lambda v: 1 if v else 0
    if typename == 'octet':
        return lambda v: v[0] if isinstance(v, (bytes, bytearray)) else int(v)
    if typename == 'char':
        return lambda v: ord(v) if isinstance(v, str) else int(v) & 0xFF
    if typename in ('float', 'double'):
        return float
    return int


def _basic(typename: str, what: str):
    """(struct code, size, array typecode, numpy dtype) of a basic type, and its coercion."""
    try:
        return _BASIC[typename], _coerce_basic(typename)
    except KeyError:
        raise NotImplementedError(f'CDR encoding of {what} is not supported') from None


def _basic_writer(typename: str):
    (code, size, _, _), coerce = _basic(typename, typename)
    packer = struct.Struct('<' + code).pack

    def write(buf, value):
        if size > 1:
            _align(buf, size)
        buf.extend(packer(coerce(value)))
    return write


def _basic_array_writer(typename: str):
    """Writes n elements of a basic type (no length prefix)."""
    (code, size, typecode, dtype), coerce = _basic(typename, f'{typename}[]')

    def write(buf, values, n):
        if n == 0:
            return  # Fast-CDR aligns only when it writes an element
        if size > 1:
            _align(buf, size)
        if isinstance(values, (bytes, bytearray)) and size == 1 and typename != 'int8':
            buf.extend(values)
            return
        if (_LITTLE and typecode is not None and type(values).__name__ == 'array'
                and getattr(values, 'typecode', None) == typecode
                and values.itemsize == size):
            buf.extend(values.tobytes())
            return
        if type(values).__module__ == 'numpy' and type(values).__name__ == 'ndarray':
            buf.extend(values.astype(dtype, copy=False).tobytes())
            return
        buf.extend(struct.pack(f'<{n}{code}', *[coerce(v) for v in values]))
    return write


def _string_writer(bounded: Optional[int]):
    def write(buf, value):
        data = value.encode('utf-8') if isinstance(value, str) else bytes(value)
        if bounded is not None and len(data) > bounded:
            raise ValueError(f'string of {len(data)} bytes exceeds its bound {bounded}')
        _align(buf, 4)
        buf.extend(struct.pack('<I', len(data) + 1))
        buf.extend(data)
        buf.append(0)
    return write


def _nested_writer(buf, value):
    _class_encoder(type(value))(buf, value)


def _type_writer(slot_type):
    """(write(buf, value)) for one field of a rosidl_parser type."""
    kind = type(slot_type).__name__
    if kind == 'BasicType':
        return _basic_writer(slot_type.typename)
    if kind == 'NamespacedType':
        return _nested_writer
    if kind == 'UnboundedString':
        return _string_writer(None)
    if kind == 'BoundedString':
        return _string_writer(int(slot_type.maximum_size))
    if kind in ('Array', 'UnboundedSequence', 'BoundedSequence'):
        element = slot_type.value_type
        fixed = int(slot_type.size) if kind == 'Array' else None
        bound = int(slot_type.maximum_size) if kind == 'BoundedSequence' else None
        element_kind = type(element).__name__
        if element_kind == 'BasicType':
            bulk = _basic_array_writer(element.typename)

            def write_elements(buf, values, n):
                if (element.typename == 'octet' and isinstance(values, (list, tuple))
                        and values and isinstance(values[0], (bytes, bytearray))):
                    values = b''.join(values)
                bulk(buf, values, n)
        else:
            one = _type_writer(element)

            def write_elements(buf, values, n):
                for value in values:
                    one(buf, value)

        def write(buf, values):
            n = len(values)
            if fixed is not None:
                if n != fixed:
                    raise ValueError(f'array of {n} elements where {fixed} are required')
            else:
                if bound is not None and n > bound:
                    raise ValueError(f'sequence of {n} elements exceeds its bound {bound}')
                _align(buf, 4)
                buf.extend(struct.pack('<I', n))
            write_elements(buf, values, n)
        return write
    raise NotImplementedError(f'CDR encoding of {kind} fields is not supported')


_class_encoders: Dict[type, Any] = {}
_class_encoders_lock = threading.Lock()


def _class_encoder(cls):
    encoder = _class_encoders.get(cls)
    if encoder is not None:
        return encoder
    message_type_name(cls)  # raises TypeError for anything that is not a ROS message class
    names = list(cls.get_fields_and_field_types().keys())
    slot_types = list(cls.SLOT_TYPES)
    if len(names) != len(slot_types):
        raise TypeError(f'{cls.__name__}: field names and SLOT_TYPES disagree')
    ops = [(name, _type_writer(t)) for name, t in zip(names, slot_types)]

    if not ops:
        def encoder(buf, msg):
            buf.append(0)  # rosidl's uint8 structure_needs_at_least_one_member
    else:
        def encoder(buf, msg):
            for name, op in ops:
                try:
                    op(buf, getattr(msg, name))
                except (struct.error, ValueError, TypeError, OverflowError) as exc:
                    raise ValueError(f'{cls.__name__}.{name}: {exc}') from exc
    with _class_encoders_lock:
        _class_encoders.setdefault(cls, encoder)
    return _class_encoders[cls]


def serialize_cdr(msg) -> bytes:
    """Exact CDR bytes of a generated ROS 2 message object (what Fast-CDR writes)."""
    buf = bytearray(_CDR_HEADER)
    _class_encoder(type(msg))(buf, msg)
    return bytes(buf)

