"""bag_info / format_bag_info: what ``ros2 bag info`` shows, checked against the files."""

from __future__ import annotations

import os
import time
from typing import List

from .errors import BagCorruptError, BagError
from .files import bag_files, summarize_file
from .layout import METADATA_FILENAME
from .metadata import FileInfo, bag_metadata_node, checked_metadata, merge_topics, read_metadata_yaml

def bag_info(path) -> dict:
    """Roughly what ``ros2 bag info`` shows: from metadata.yaml, else from the files.

    The files are checked against the metadata first: every listed file must be
    inside the bag folder, present, end in a valid footer and summary, have
    intact chunks, and hold the message counts and times metadata.yaml states;
    every .mcap file of the folder must be listed. Any difference raises
    :class:`BagCorruptError` (``recoverable`` when :func:`recover_bag` fixes it),
    so the figures returned are the ones the files hold.
    """
    path = os.fspath(path)
    folder, files = bag_files(path)
    node = read_metadata_yaml(folder) if folder else None
    if folder and node is None and not files:
        raise BagError(f'{folder}: not a bag: no {METADATA_FILENAME} and no .mcap files')
    infos = [summarize_file(f, verify=True) for f in files]
    if node is None:
        meta = checked_metadata(bag_metadata_node(infos, {}, ''), folder or path)
        meta['ros_distro'] = None
        source = 'files'
    else:
        meta = checked_metadata(node, folder)
        _check_against_files(folder, meta, files, infos)
        source = METADATA_FILENAME
    count = meta['message_count']
    start, duration = meta['start_ns'], meta['duration_ns']
    return {
        'path': path,
        'source': source,
        'version': meta['version'],
        'storage_identifier': meta['storage_identifier'],
        'ros_distro': meta['ros_distro'],
        'files': [{'path': f['path'], 'message_count': f['message_count'],
                   'start_ns': f['start_ns'], 'duration_ns': f['duration_ns']}
                  for f in meta['files']],
        'relative_file_paths': meta['relative_file_paths'],
        'bag_size': sum(os.path.getsize(f) for f in files),
        'message_count': count,
        'start_ns': start if count else None,
        'end_ns': start + duration if count else None,
        'duration_ns': duration,
        'topics': meta['topics'],
        'types': sorted({t['type'] for t in meta['topics']}),
        'custom_data': meta['custom_data'],
    }


def _check_against_files(folder: str, meta: dict, files: List[str], infos: List[FileInfo]):
    """Raise a recoverable BagCorruptError where metadata.yaml and the files disagree."""
    meta_path = os.path.join(folder, METADATA_FILENAME)

    def mismatch(problem):
        raise BagCorruptError(meta_path, problem,
                              hint=f'recover_bag({folder!r}) regenerates it from the files',
                              recoverable=True)
    listed = {os.path.realpath(os.path.join(folder, n)) for n in meta['relative_file_paths']}
    for extra in files:
        if os.path.realpath(extra) not in listed:
            mismatch(f'{os.path.basename(extra)} is in the bag folder but not in '
                     'relative_file_paths (a writer died before closing it?)')
    by_path = {f['path']: f for f in meta['files']}
    for name, info in zip(meta['relative_file_paths'], infos):
        entry = by_path.get(name)
        if entry is None:
            if meta['files'] or meta['version'] >= 5:
                mismatch(f'files has no entry for {name}')
            continue
        if entry['message_count'] != info.message_count:
            mismatch(f'files entry {name} says {entry["message_count"]} messages, the file '
                     f'holds {info.message_count}')
        if info.message_count and (entry['start_ns'], entry['duration_ns']) != (
                info.start_ns, info.duration_ns):
            mismatch(f'files entry {name} gives other start/duration than the file\'s '
                     'messages')
    for entry in meta['files']:
        if entry['path'] not in meta['relative_file_paths']:
            mismatch(f'files entry {entry["path"]} is not in relative_file_paths')
    total = sum(i.message_count for i in infos)
    if meta['message_count'] != total:
        mismatch(f'message_count is {meta["message_count"]}, the files hold {total}')
    if total:
        start = min(i.start_ns for i in infos if i.message_count)
        end = max(i.end_ns for i in infos if i.message_count)
        if (meta['start_ns'], meta['duration_ns']) != (start, end - start):
            mismatch(f'starting_time/duration ({meta["start_ns"]}, {meta["duration_ns"]} ns) '
                     f'differ from the messages\' ({start}, {end - start} ns)')
    stated = {t['name']: t['message_count'] for t in meta['topics']}
    held = {t.name: t.message_count for t in merge_topics(infos)}
    for name in sorted(set(stated) | set(held)):
        if stated.get(name, 0) != held.get(name, 0):
            mismatch(f'topic {name}: topics_with_message_count says {stated.get(name, 0)} '
                     f'messages, the files hold {held.get(name, 0)}')


def _human_size(n: int) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n} {unit}' if unit == 'B' else f'{n:.1f} {unit}'
        n /= 1024.0
    return f'{n} B'


def _format_time(ns: int) -> str:
    stamp = time.strftime('%b %d %Y %H:%M:%S', time.localtime(ns // 1_000_000_000))
    frac = ns % 1_000_000_000
    return f'{stamp}.{frac:09d} ({ns // 1_000_000_000}.{frac:09d})'


def format_bag_info(info: dict) -> str:
    """``bag_info`` as text, laid out like ``ros2 bag info``."""
    label = '{:<19}'.format
    names = info['relative_file_paths'] or [f['path'] for f in info['files']]
    lines = [label('Files:') + (names[0] if names else '')]
    lines += [' ' * 19 + n for n in names[1:]]
    lines.append(label('Bag size:') + _human_size(info['bag_size']))
    lines.append(label('Storage id:') + str(info['storage_identifier']))
    lines.append(label('ROS Distro:') + str(info['ros_distro'] or 'unknown'))
    lines.append(label('Duration:') + f"{info['duration_ns'] / 1e9:.9f}s")
    if info['message_count']:
        lines.append(label('Start:') + _format_time(info['start_ns']))
        lines.append(label('End:') + _format_time(info['end_ns']))
    lines.append(label('Messages:') + str(info['message_count']))
    topic_lines = [f"Topic: {t['name']} | Type: {t['type']} | Count: {t['message_count']} | "
                   f"Serialization Format: {t['serialization_format']}" for t in info['topics']]
    lines.append(label('Topic information:') + (topic_lines[0] if topic_lines else ''))
    lines += [' ' * 19 + t for t in topic_lines[1:]]
    return '\n'.join(lines)

