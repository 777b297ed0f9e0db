"""Type names, full message definitions and type hashes, as rosbag2 Jazzy writes them.

The schema text is built as rosbag2_cpp's local_message_definition_source.cpp
``get_full_text`` does: the type's ``share/<pkg>/msg/<Type>.msg`` verbatim,
then for each dependency -- collected from the first token of each line,
primitives dropped, bare names prefixed with the package, in bytewise order
-- not emitted yet: ``"\\n"``, a line of 80 ``=``, ``"MSG: " + name + "\\n"``
and that dependency's text, depth first. Without a .msg the same is done with
``.idl`` files (``IDL:`` delimiters, encoding ``ros2idl``).
"""

from __future__ import annotations

import importlib
import json
import os
import re
from typing import Dict, List, Tuple

from .errors import BagError

DELIMITER = '=' * 80

def message_type_name(msg_or_class) -> str:
    """``pkg/msg/Type`` of a generated ROS 2 message object or class, or of a type string."""
    if isinstance(msg_or_class, str):
        return normalise_type_name(msg_or_class)
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    parts = cls.__module__.split('.')
    if (len(parts) < 2 or not hasattr(cls, 'SLOT_TYPES')
            or not hasattr(cls, 'get_fields_and_field_types')):
        raise TypeError(f'{cls.__module__}.{cls.__qualname__} is not a generated ROS 2 '
                        'message class')
    return f'{parts[0]}/{parts[1]}/{cls.__name__}'


def normalise_type_name(name: str) -> str:
    parts = name.strip().split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(re.fullmatch(r'[A-Za-z][A-Za-z0-9_]*', p) for p in parts):
        raise ValueError(f'{name!r} is not a ROS 2 type name like pkg/msg/Type')
    return '/'.join(parts)


def _share_dir(package: str) -> str:
    from ament_index_python.packages import get_package_share_directory
    return get_package_share_directory(package)


class _DefinitionNotFound(Exception):
    pass


# local_message_definition_source.cpp: MSG_FIELD_TYPE_REGEX, IDL_FIELD_TYPE_REGEX, PRIMITIVE_TYPES
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)', re.ASCII)
_PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'})


def _definition_dependencies(fmt: str, text: str, package: str) -> List[str]:
    deps = set()
    if fmt == 'msg':
        for match in _MSG_FIELD_TYPE.finditer(text):
            name = match.group(1)
            if name in _PRIMITIVE_TYPES:
                continue
            deps.add(name if '/' in name else f'{package}/{name}')
    else:
        deps.update(m.group(1) for m in _IDL_INCLUDE.finditer(text))
    # std::set<std::string>: bytewise order.
    return sorted(deps, key=lambda s: s.encode())


def _load_definition_file(name: str, fmt: str) -> Tuple[str, str]:
    parts = name.split('/')
    if len(parts) == 2:
        package, iface, type_ = parts[0], 'msg', parts[1]
    elif len(parts) == 3:
        package, iface, type_ = parts
    else:
        raise _DefinitionNotFound(name)
    try:
        share = _share_dir(package)
    except Exception as exc:  # PackageNotFoundError, or no ament index at all
        raise _DefinitionNotFound(name) from exc
    path = os.path.join(share, iface, f'{type_}.{fmt}')
    try:
        # newline='' keeps the file's bytes (rosbag2 reads it with istreambuf_iterator).
        with open(path, encoding='utf-8', newline='') as f:
            return f.read(), package
    except OSError as exc:
        raise _DefinitionNotFound(name) from exc


def _full_text(root: str, fmt: str) -> str:
    seen = set()
    cache: Dict[str, Tuple[str, List[str]]] = {}

    def spec(name):
        if name not in cache:
            text, package = _load_definition_file(name, fmt)
            cache[name] = (text, _definition_dependencies(fmt, text, package))
        return cache[name]

    def delimiter(name):
        return f'{DELIMITER}\n{"MSG" if fmt == "msg" else "IDL"}: {name}\n'

    def append(name, depth):
        if depth <= 0:
            raise BagError(f'reached max recursion depth resolving definition of {root}')
        text, deps = spec(name)
        out = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out.append('\n')
                out.append(delimiter(dep))
                out.append(append(dep, depth - 1))
        return ''.join(out)

    if fmt == 'msg':
        return append(root, 50)
    return delimiter(root) + append(root, 50)


_definition_cache: Dict[str, Tuple[str, str]] = {}


def message_definition(type_name: str) -> Tuple[str, str]:
    """``(encoding, full text)`` of a type, as rosbag2 Jazzy puts it in the MCAP schema."""
    type_name = normalise_type_name(type_name)
    if type_name not in _definition_cache:
        try:
            result = ('ros2msg', _full_text(type_name, 'msg'))
        except _DefinitionNotFound:
            try:
                result = ('ros2idl', _full_text(type_name, 'idl'))
            except _DefinitionNotFound:
                # MessageDefinition::empty_message_definition_for
                result = ('unknown', '')
        _definition_cache[type_name] = result
    return _definition_cache[type_name]


def type_description_hash(type_name: str) -> str:
    """The ``RIHS01_...`` hash of ``share/<pkg>/msg/<Type>.json`` ('' when there is none)."""
    type_name = normalise_type_name(type_name)
    package, iface, type_ = type_name.split('/')
    try:
        path = os.path.join(_share_dir(package), iface, f'{type_}.json')
        with open(path, encoding='utf-8') as f:
            data = json.load(f)
    except Exception:
        return ''
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == type_name:
            return entry.get('hash_string', '')
    return ''


def message_class(type_name: str):
    """The generated Python class of ``pkg/msg/Type``."""
    package, iface, type_ = normalise_type_name(type_name).split('/')
    return getattr(importlib.import_module(f'{package}.{iface}'), type_)

