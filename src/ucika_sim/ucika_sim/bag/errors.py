"""What can be wrong with a bag: each error names the file and the problem."""

import os

class BagError(Exception):
    """Anything wrong with a bag that is not a programming error."""


class BagCorruptError(BagError):
    """A bag file cannot be read; ``path`` names the file, ``problem`` what is broken.

    ``recoverable`` says whether :func:`recover_bag` repairs it (true unless a
    ``hint`` says otherwise and ``recoverable`` is not given)."""

    def __init__(self, path, problem, hint=None, recoverable=None):
        self.path = os.fspath(path)
        self.problem = problem
        if recoverable is None:
            recoverable = hint is None
        self.recoverable = bool(recoverable)
        if hint is None:
            hint = (f'recover_bag({self.path!r}) salvages every complete record '
                    'into a new valid file')
        self.hint = hint
        super().__init__(f'{self.path}: {problem}; {hint}')


class BagWriteError(BagError, OSError):
    """Writing a bag failed (disk full, read-only, I/O error); ``path`` names the file.

    Also an OSError with the original ``errno``, so callers that handle OSError
    keep working. What was flushed before the failure stays recoverable."""

    def __init__(self, path, cause: OSError, what='cannot write', hint=None):
        self.path = os.fspath(path)
        self.cause = cause
        reason = cause.strerror or str(cause)
        message = f'{self.path}: {what} ({reason})' + (f'; {hint}' if hint else '')
        super().__init__(cause.errno, message)
        self.filename = self.path

    def __str__(self):
        return self.args[1]


class BagTruncatedError(BagCorruptError):
    """The file has no footer/summary: its writer was killed or never closed."""

