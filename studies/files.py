"""How the studies write: strict JSON, write errors that name their file, outputs replaced together.

Records become JSON through `model.atomic.json_text` (re-exported here), the project's one
place for it: a missing value (NaN, a float that is not finite) is written as ``null``, never as
the ``NaN`` that other JSON readers refuse, and `json_value` maps ``null`` back to NaN where a
reader expects a number. `named_write` turns a
write error that names no file (a full disk raises ENOSPC with ``filename`` None, or names the
temporary file beside the target) into one naming the file the study was writing. `write_together`
writes a command's set of outputs: every file goes to a temporary beside it, and only when all
are written are they renamed over the old ones, so a failure leaves the old set whole.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

from model.atomic import atomic_paths, atomic_write_text, json_text, json_value

__all__ = ["json_text", "json_value", "named_write", "write_json", "write_together"]


@contextlib.contextmanager
def named_write(path) -> Iterator[None]:
    """Re-raise an OSError of writing `path` so that it names `path` (not None, not a
    temporary file), with its errno and message."""
    try:
        yield
    except OSError as error:
        if error.errno is None or error.filename == str(path):
            raise
        raise type(error)(error.errno, error.strerror or str(error), str(path)) from error


def write_json(path, value) -> None:
    """`json_text` of `value`, indented, written atomically to `path`; errors name `path`."""
    with named_write(path):
        atomic_write_text(path, json_text(value, indent=2))


def write_together(
    writers: Mapping[Path, Callable[[Path], None]], last: Callable[[], None] | None = None
) -> list[Path]:
    """Write a command's outputs together: ``writers[path](temporary)`` writes each one's
    content to a temporary file beside it, and only once every one has succeeded are they all
    renamed over their targets. If one fails, every temporary file is removed, no target is
    touched and the error (naming the target, see `named_write`) is raised. `last`, if given,
    writes one more output atomically by itself (a figure through `studies.figures`), after
    the others' temporaries and before their renames: if it fails, none is replaced either.

    Returns
    -------
    list of Path
        The targets, in the order given.
    """
    targets = [Path(path) for path in writers]
    with atomic_paths(*targets) as temporaries:
        for target, temporary, write in zip(targets, temporaries, writers.values(), strict=True):
            with named_write(target):
                write(temporary)
        if last is not None:
            last()
    # Leaving `atomic_paths` renamed each temporary over its target; an exception inside it
    # made each of them remove its temporary instead.
    return targets
