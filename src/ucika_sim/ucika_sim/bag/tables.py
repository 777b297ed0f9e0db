"""Bag messages as tables: one pandas DataFrame per topic, flattened columns.

Each decoded message (``mcap_ros2``'s dynamic objects, attribute access like
the ROS type) becomes one row:

* nested fields are joined with dots: ``pose.position.x``;
* a ``builtin_interfaces/Time`` or ``Duration`` is one column in seconds
  (``header.stamp``), ``sec + nanosec / 1e9``;
* a sequence of messages is indexed: ``status.0.name``, ``status.1.name``;
* a sequence of numbers, booleans or strings of at most
  :data:`MAX_EXPANDED_ELEMENTS` elements is indexed too (``position.0``,
  ``pose.covariance.35``); a longer one stays one cell holding the list;
* every row starts with ``log_time_s`` (the bag's log time in seconds) and
  ``log_time_ns`` (the same, exact).

Messages of one topic with sequences of different lengths give the union of
the columns, missing cells empty (NaN).
"""

from __future__ import annotations

import json
import os
import re
from typing import Iterable

import pandas as pd

#: Longest sequence of plain values spread over indexed columns.
MAX_EXPANDED_ELEMENTS = 64
_TIME_TYPES = {"Time", "Duration"}
FORMATS = ("csv", "parquet")


def _is_time(value) -> bool:
    kind = str(getattr(value, "_type", ""))
    return kind.startswith("builtin_interfaces/") and kind.rsplit("/", 1)[-1] in _TIME_TYPES


def _is_message(value) -> bool:
    return hasattr(type(value), "__slots__") and hasattr(value, "_type")


def _plain(value):
    """A cell value pandas stores as it is (numbers, bools, strings)."""
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    return value


def flatten_message(message, prefix: str = "", row: dict | None = None) -> dict:
    """One decoded message as ``{column: value}`` (see the module docstring)."""
    row = {} if row is None else row
    if _is_time(message):
        row[prefix] = message.sec + message.nanosec * 1e-9
        return row
    if _is_message(message):
        for name in type(message).__slots__:
            flatten_message(getattr(message, name), f"{prefix}.{name}" if prefix else name, row)
        return row
    value = _plain(message)
    if isinstance(value, (list, tuple)):
        if any(_is_message(item) for item in value):
            for index, item in enumerate(value):
                flatten_message(item, f"{prefix}.{index}", row)
        elif len(value) <= MAX_EXPANDED_ELEMENTS:
            for index, item in enumerate(value):
                row[f"{prefix}.{index}"] = _plain(item)
        else:
            row[prefix] = list(value)
        return row
    if hasattr(value, "tolist"):  # a numpy array or scalar from a fixed-size field
        return flatten_message(value.tolist(), prefix, row)
    row[prefix] = value
    return row


def topic_tables(messages: Iterable) -> dict:
    """``{topic: DataFrame}`` of ``(topic, type_name, time_ns, message)`` tuples, in the given order."""
    rows: dict = {}
    for topic, _type_name, time_ns, message in messages:
        row = {"log_time_s": time_ns * 1e-9, "log_time_ns": int(time_ns)}
        rows.setdefault(topic, []).append(flatten_message(message, row=row))
    return {topic: pd.DataFrame(topic_rows) for topic, topic_rows in rows.items()}


def table_file_name(topic: str, fmt: str) -> str:
    """File name of a topic's table: ``/replay/pose`` -> ``replay.pose.csv``; never a path."""
    stem = re.sub(r"[^A-Za-z0-9_.~-]", "_", topic.strip("/").replace("/", "."))
    # leading dots would make "." or ".." (a path component) or a hidden file
    return f"{stem.lstrip('.') or '_'}.{fmt}"


def write_tables(tables: dict, folder, fmt: str) -> list:
    """Write each topic's table into ``folder`` (created); returns the paths written.

    CSV cells holding a whole list are written as JSON text; parquet keeps them as lists.
    """
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: choose one of {', '.join(FORMATS)}")
    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    written, names = [], set()
    for topic, table in tables.items():
        name = table_file_name(topic, fmt)
        if name in names:
            raise ValueError(f"topics {topic!r} and another one both map to the file name {name!r}")
        names.add(name)
        path = os.path.join(folder, name)
        if fmt == "csv":
            listed = [c for c in table.columns if table[c].map(lambda v: isinstance(v, list)).any()]
            out = table.copy()
            for column in listed:
                out[column] = out[column].map(lambda v: json.dumps(v) if isinstance(v, list) else v)
            out.to_csv(path, index=False)
        else:
            table.to_parquet(path, index=False)
        written.append(path)
    return written
