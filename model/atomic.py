"""Safe output files: a result is either all there or not there at all, and never costs a file.

`atomic_path` and `atomic_write_text` write every file the project produces; `atomic_paths`
replaces a command's several outputs together; `json_text` is the one way a record becomes
JSON (strict: a missing number is ``null``, never ``NaN``). `check_outputs` is
what a command calls before it starts working: it refuses an output that is one of the command's
inputs or another of its outputs, and one that could not be written, so that nothing is lost and
no long computation ends in an unwritable path.

Temporary files are named ``.NAME.<pid>.<8 hex>.tmp`` beside their target NAME, `<pid>` being
the writing process's. A process killed while writing (SIGKILL, a power cut) cannot remove its
own, so every atomic write of NAME first removes the temporaries of NAME whose process no longer
runs (`remove_stale_temporaries`), and the next run of any command cleans up after the last.
Temporaries of the older pattern without a pid (``.NAME.<8 hex>.tmp``) are removed once they are
an hour old: no single write takes that long. A process on another machine writing into a
shared folder is not told apart from a dead one here: do not point two machines' commands at
one folder (the run and study locks refuse that on one machine only).
"""

from __future__ import annotations

import codecs
import contextlib
import json
import math
import os
import re
import secrets
import shutil
import stat
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

from model.processes import process_runs


class OutputError(ValueError):
    """An output path a command must not or cannot write; `option` names the option."""

    def __init__(self, option: str, message: str):
        super().__init__(message)
        self.option = option


# The temporary's name after ``.NAME.``: this pattern's, and the older one's without a pid.
_TEMPORARY = re.compile(r"(?:(?P<pid>[0-9]+)\.)?[0-9a-f]{8}\.tmp")
OLD_TEMPORARY_AGE_S = 3600.0  # a pid-less temporary older than this is left by a dead process


def remove_stale_temporaries(folder, name: str) -> list[Path]:
    """Remove the temporaries of `folder`/`name` left by processes that no longer run.

    Those of this pattern (``.NAME.<pid>.<hex>.tmp``) whose pid runs no process, and those of
    the older one (``.NAME.<hex>.tmp``) an hour old or more; a temporary of a running process
    (this one included) is never touched. Returns the paths removed; a folder that cannot be
    listed, or a file that vanished meanwhile, is no error.
    """
    folder = Path(folder)
    prefix = f".{name}."
    removed = []
    try:
        entries = [entry for entry in os.scandir(folder) if entry.name.startswith(prefix)]
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        match = _TEMPORARY.fullmatch(entry.name[len(prefix) :])
        if match is None:
            continue
        pid = match["pid"]
        try:
            if pid is not None:
                stale = int(pid) != os.getpid() and not process_runs(int(pid))
            else:
                stale = now - entry.stat(follow_symlinks=False).st_mtime >= OLD_TEMPORARY_AGE_S
            if stale and entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            continue  # gone meanwhile, or not ours to remove: the write goes on regardless
    return removed


def _new_temporary(folder: Path, name: str, mode: int) -> Path:
    """Create an empty, unique ``.NAME.<pid>.XXXXXXXX.tmp`` in `folder` with `mode` (less the
    umask), first removing the stale temporaries of NAME (see the module docstring)."""
    remove_stale_temporaries(folder, name)
    for _ in range(100):
        candidate = folder / f".{name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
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
    except BaseException as error:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        if (
            isinstance(error, OSError)
            and error.errno is not None
            and error.filename in (None, str(temporary))
        ):
            # A full disk names no file (or the hidden temporary): name the file asked for.
            raise type(error)(error.errno, error.strerror, str(given)) from error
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


@contextlib.contextmanager
def atomic_paths(*paths):
    """Yield one temporary path per path (as `atomic_path`); the files are replaced together.

    Nothing is renamed until every temporary has been written: an exception (a write error,
    Ctrl-C) while any of them is written leaves every path as it was, so a command's outputs
    (a plan and its history) never mix two runs. The renames then follow one another, each
    atomic on its own. A write error that names no file (a full disk) is raised naming them
    all, as which one was being written is not known here: a caller that wants one name wraps
    each write.
    """
    with contextlib.ExitStack() as stack:
        temporaries = [stack.enter_context(atomic_path(path)) for path in paths]
        try:
            yield temporaries
        except OSError as error:
            if error.filename is not None or error.errno is None:
                raise
            named = " or ".join(str(path) for path in paths)
            raise type(error)(error.errno, error.strerror, named) from error


# --- strict JSON -------------------------------------------------------------------------------
def _finite_or_none(value):
    """`value` with every float that is not finite (NaN, inf) replaced by None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: _finite_or_none(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(item) for item in value]
    if hasattr(value, "item") and callable(value.item):  # a numpy scalar
        return _finite_or_none(value.item())
    return value


def json_text(value, **options) -> str:
    """Strict JSON of `value` (``options`` as `json.dumps`'s), a final newline added; a float
    that is not finite is written as ``null`` (JSON has no NaN)."""
    return json.dumps(_finite_or_none(value), allow_nan=False, **options) + "\n"


def json_value(value):
    """A number read back from `json_text`: ``null`` is NaN again, anything else as it is."""
    return math.nan if value is None else value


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


def read_utf8_text(
    path, error: type[Exception], what: str, form: str, *, max_bytes: int | None = None
) -> str:
    """The text of the input file `path`, UTF-8 with an optional byte-order mark (editors on
    Windows write one); an unreadable or non-UTF-8 file raises `error` naming the path, `what`
    it is ("plan file") and the byte at fault, and says that it should be `form` text. A file
    larger than `max_bytes` is refused by its size before it is read (naming both)."""
    path = Path(path)
    try:
        if max_bytes is not None:
            size = path.stat().st_size
            if size > max_bytes:
                raise error(
                    f"{path}: {size} bytes is too large for a {what} (at most {max_bytes} "
                    "bytes are read); is it the right file?"
                )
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
