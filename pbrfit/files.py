"""Files pbrfit writes and small text files it reads.

Every output goes to a temporary file beside its target and is renamed into place when
complete (:class:`atomic_output`), so a failed or interrupted write never leaves a
half-written file, and an existing file is only replaced when asked (``force``).
"""

from __future__ import annotations

import errno
import os
import tempfile

from .errors import InputError

__all__ = ["atomic_output", "missing", "numbered_lines", "read_lines", "write_text"]


class atomic_output:
    """Context manager yielding a temporary path beside ``path`` (same extension); on success
    it is renamed onto ``path``, on error removed. Refuses to overwrite unless ``force``."""

    def __init__(self, path: str | os.PathLike, *, force: bool = False):
        self.path = os.fspath(path)
        if os.path.islink(self.path):     # the file it names is written (and checked), and the link stays
            self.path = os.path.realpath(self.path)
        if os.path.isdir(self.path):
            raise InputError(f"cannot write {self.path}: it is a folder; give a file name")
        if os.path.exists(self.path) and not force:
            raise InputError(f"{self.path} already exists; pass --force to overwrite it (force=True from Python)")
        if os.path.exists(self.path) and not os.path.isfile(self.path):
            raise InputError(f"cannot write {self.path}: it is not a regular file (a pipe or a device), which a "
                             "complete file cannot replace; give a file name")
        directory = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(directory):
            parent = directory
            while parent and not os.path.exists(parent):
                parent = os.path.dirname(parent)
            if os.path.exists(parent) and not os.path.isdir(parent):
                raise InputError(f"cannot write {self.path}: {parent} is a file, not a folder; choose another path")
            raise InputError(f"cannot write {self.path}: folder {directory} does not exist; create it first")
        try:   # a file that vanishes on close: the folder takes new files (permissions, read-only mounts)
            tempfile.TemporaryFile(dir=directory).close()
        except OSError as e:
            raise InputError(f"cannot write {self.path}: folder {directory} is not writable ({e.strerror}); "
                             "choose a folder you can write to") from None

    def __enter__(self) -> str:
        directory, name = os.path.split(os.path.abspath(self.path))
        base, ext = os.path.splitext(name)
        try:
            fd, self.tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=f".tmp{ext}", dir=directory)
        except OSError as e:
            raise InputError(f"cannot write {self.path} ({e.strerror}); choose a folder you can write to") from None
        os.close(fd)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self.tmp, 0o666 & ~umask)   # mkstemp makes 0600; outputs get the usual mode
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            os.replace(self.tmp, self.path)
        elif os.path.exists(self.tmp):
            os.remove(self.tmp)
        return False


def write_text(path: str | os.PathLike, text: str, *, force: bool = False) -> None:
    """Write a text file (JSON, tables, light files) atomically; see :class:`atomic_output`."""
    with atomic_output(path, force=force) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)


def missing(path: str, what: str, fix: str = "check the path") -> InputError:
    """The error for a ``path`` that cannot be opened because it is not there: a symbolic link
    that loops or points nowhere is named as such, not as a missing file."""
    if os.path.islink(path):
        try:
            os.stat(path)
        except OSError as e:
            if e.errno == errno.ELOOP:
                return InputError(f"{what} {path} is a symbolic link that loops (it leads back to itself); "
                                  "point it at the real file")
        return InputError(f"{what} {path} is a symbolic link to {os.readlink(path)}, which does not exist; "
                          "fix the link")
    return InputError(f"{what} {path} does not exist; {fix}")


def read_lines(path: str, what: str) -> list[str]:
    """The non-empty lines of a small text file, lines starting with ``#`` (comments) left
    out, or an :class:`InputError` saying why not."""
    return [line for _, line in numbered_lines(path, what)]


def numbered_lines(path: str, what: str) -> list[tuple[int, str]]:
    """:func:`read_lines` with each line's number in the file (from 1, blank and comment lines
    counted), for errors that name the line a user must fix."""
    try:
        with open(path, encoding="utf-8-sig") as f:
            return [(i, line.strip()) for i, line in enumerate(f, 1)
                    if line.strip() and not line.lstrip().startswith("#")]
    except FileNotFoundError:
        raise missing(path, what, "add it") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read {what} {path} ({e}); pass a readable UTF-8 text file") from None
