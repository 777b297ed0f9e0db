"""Disk faults (read-only folders and mounts, a full disk) found early and told in one line."""

from __future__ import annotations

import errno
import os
import pathlib
import tempfile

#: Bytes written (and synced) by :func:`check_writable`: a full disk refuses even this.
PROBE_BYTES = 4096


def nearest_existing(path) -> pathlib.Path:
    """``path`` itself if it exists, else its closest existing ancestor (where it would be created)."""
    path = pathlib.Path(os.path.abspath(path))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_writable(path) -> None:
    """Raise OSError (with ``filename``) unless files can be created and written in the folder ``path``
    (or, while it does not exist, where it would be created).

    Writes and syncs PROBE_BYTES in a nameless temporary file: a permission check
    alone misses read-only mounts, a full disk and root's exemption from modes.
    """
    folder = nearest_existing(path)
    if not folder.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(folder))
    try:
        with tempfile.TemporaryFile(dir=folder) as probe:
            probe.write(b"\0" * PROBE_BYTES)
            probe.flush()
            os.fsync(probe.fileno())
    except OSError as error:
        raise OSError(error.errno, error.strerror or str(error), str(folder)) from None


def describe(error: OSError, where) -> str:
    """'<path>: <cause>' for an OSError; ``where`` names the path when the error does not."""
    path = getattr(error, "path", None) or error.filename or where
    cause = getattr(error, "cause", None)
    reason = (cause.strerror if cause is not None else None) or error.strerror or str(error)
    return f"{path}: {reason}"
