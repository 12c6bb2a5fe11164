"""Safe output files: a result is either all there or not there at all, and never costs a file.

`atomic_path` and `atomic_write_text` write every file the project produces. `check_outputs` is
what a command calls before it starts working: it refuses an output that is one of the command's
inputs or another of its outputs, and one that could not be written, so that nothing is lost and
no long computation ends in an unwritable path.
"""

from __future__ import annotations

import codecs
import contextlib
import os
import secrets
import shutil
import stat
import tempfile
from pathlib import Path


class OutputError(ValueError):
    """An output path a command must not or cannot write; `option` names the option."""

    def __init__(self, option: str, message: str):
        super().__init__(message)
        self.option = option


def _new_temporary(folder: Path, name: str, mode: int) -> Path:
    """Create an empty, unique ``.NAME.XXXXXXXX.tmp`` in `folder` with `mode` (less the umask)."""
    for _ in range(100):
        candidate = folder / f".{name}.{secrets.token_hex(4)}.tmp"
        try:
            handle = os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
        except FileExistsError:
            continue
        os.close(handle)
        return candidate
    raise FileExistsError(f"{folder}: no free temporary name for {name}")


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path to write; on success its content becomes `path`'s.

    - A regular file (or a new one) is replaced in one rename of a temporary file beside it. On
      an exception the temporary file is removed and `path` keeps whatever it held before.
    - A symlink is followed: its final target is replaced, the link stays a link (a dangling
      link creates its target).
    - An existing file keeps its permission bits (and, where allowed, its owner and group); a
      new file gets ``0o666`` less the umask, as any program's output would.
    - Anything else that exists and is not a directory (a device such as ``/dev/null``, a FIFO,
      a socket) is never renamed over: the finished content is written *to it directly* (not
      atomic; a device such as ``/dev/full`` raises its OSError then). The temporary file lives
      in the system's temporary directory in that case.
    - A directory raises IsADirectoryError. Missing parent directories are created.
    """
    given = Path(path)
    try:
        existing = os.stat(given)  # follows symlinks
    except FileNotFoundError:
        existing = None
    if existing is not None and stat.S_ISDIR(existing.st_mode):
        raise IsADirectoryError(21, "Is a directory; cannot write a file there", str(given))
    if existing is not None and not stat.S_ISREG(existing.st_mode):
        with _direct_write(given) as temporary:
            yield temporary
        return
    target = Path(os.path.realpath(given))  # the link's final target; the link is kept
    target.parent.mkdir(parents=True, exist_ok=True)
    kept = None if existing is None else stat.S_IMODE(existing.st_mode)
    temporary = _new_temporary(target.parent, target.name, 0o666 if kept is None else kept & 0o777)
    try:
        if existing is not None:
            os.chmod(temporary, kept)  # exactly the old bits, whatever the umask
            with contextlib.suppress(OSError):
                if (existing.st_uid, existing.st_gid) != (os.geteuid(), os.getegid()):
                    os.chown(temporary, existing.st_uid, existing.st_gid)
        yield temporary
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


@contextlib.contextmanager
def _direct_write(path: Path):
    """`atomic_path` for a device or FIFO: write the finished content into it, replace nothing."""
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp")
    os.close(handle)
    temporary = Path(name)
    try:
        yield temporary
        try:
            with open(temporary, "rb") as source, open(path, "wb") as sink:
                shutil.copyfileobj(source, sink)
        except OSError as error:
            if error.filename is None and error.errno is not None:  # ENOSPC names no file
                raise type(error)(error.errno, error.strerror, str(path)) from error
            raise
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)


def atomic_write_text(path, text: str) -> None:
    """Write `text` to `path` atomically (UTF-8); see `atomic_path`."""
    with atomic_path(path) as temporary:
        temporary.write_text(text, encoding="utf-8")


# --- checks before a command starts -------------------------------------------------------------
def _identity(path):
    """What makes two paths the same file: the inode of a regular file that exists, else the
    resolved path; None for a device or FIFO (several outputs may share /dev/null)."""
    try:
        found = os.stat(path)
    except FileNotFoundError:
        return ("path", os.path.realpath(path))
    except OSError:
        return None
    if stat.S_ISREG(found.st_mode):
        return ("inode", found.st_dev, found.st_ino)
    return None


def _check_folder(option: str, shown, folder: Path) -> None:
    """`folder` exists as a writable directory, or would be created under one."""
    ancestor = folder
    while not os.path.lexists(ancestor) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(option, f"{shown}: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(option, f"{shown}: the directory {ancestor} is not writable")


def _check_file(option: str, path) -> None:
    try:
        found = os.stat(path)
    except FileNotFoundError:
        found = None
    except OSError as error:  # e.g. a parent that is a file, a symlink loop
        if isinstance(error, NotADirectoryError):
            _check_folder(option, path, Path(os.path.realpath(path)).parent)
        raise OutputError(option, f"{path}: {error.strerror}") from None
    if found is not None and stat.S_ISDIR(found.st_mode):
        raise OutputError(option, f"{path} is a directory, not a file")
    if found is not None and not stat.S_ISREG(found.st_mode):
        if not os.access(path, os.W_OK):
            raise OutputError(option, f"{path} is not writable")
        return
    _check_folder(option, path, Path(os.path.realpath(path)).parent)


def check_outputs(outputs=(), inputs=(), directories=()) -> None:
    """Refuse, before any work, the outputs a command must not or cannot write.

    Parameters
    ----------
    outputs : iterable of (option, path)
        The files the command writes; a None path (an option not given) is skipped.
    inputs : iterable of (option, path)
        The files it reads: no output may be one of them.
    directories : iterable of (option, path)
        Directories it writes into (created if missing).

    Raises
    ------
    OutputError
        Naming the option and the path, for an output that is the same file as an input or as
        an earlier output (resolved paths, symlinks and hard links included; devices such as
        /dev/null may be shared), an empty path, a directory, a path under a file, or a
        directory that is not writable.
    """
    seen = []
    for option, path in inputs:
        if path is not None:
            seen.append((option, path, _identity(path), "it would replace that input"))
    for option, path in outputs:
        if path is None:
            continue
        if os.fspath(path) == "":
            raise OutputError(option, "the path is empty")
        _check_file(option, path)
        identity = _identity(path)
        for other, other_path, other_identity, loss in seen:
            if identity is not None and identity == other_identity:
                raise OutputError(
                    option,
                    f"{path} is the same file as {other} {other_path} ({loss}); "
                    "choose another path",
                )
        seen.append((option, path, identity, "one output would replace the other"))
    for option, path in directories:
        if path is None:
            continue
        if os.fspath(path) == "":
            raise OutputError(option, "the path is empty")
        if os.path.exists(path) and not os.path.isdir(path):
            raise OutputError(option, f"{path} is not a directory")
        _check_folder(option, path, Path(os.path.realpath(path)))


def read_utf8_text(path, error: type[Exception], what: str, form: str) -> str:
    """The text of the input file `path`, UTF-8 with an optional byte-order mark (editors on
    Windows write one); an unreadable or non-UTF-8 file raises `error` naming the path, `what`
    it is ("plan file") and the byte at fault, and says that it should be `form` text."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as cause:
        raise error(f"cannot read {what} {path}: {cause}") from cause
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as cause:
        at = cause.start + (3 if raw.startswith(codecs.BOM_UTF8) else 0)
        raise error(
            f"{path}: not UTF-8 text (byte {at} is {raw[at : at + 1]!r}); a {what} is {form}"
        ) from None
