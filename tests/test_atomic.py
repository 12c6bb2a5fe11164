"""The atomic writer (`model.atomic`): what it replaces, what it keeps, what it refuses."""

import os
import stat

import pytest

from model import atomic
from model.atomic import atomic_path, atomic_write_text


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_a_write_replaces_the_file_in_one_piece(tmp_path):
    path = tmp_path / "a.txt"
    atomic_write_text(path, "one")
    atomic_write_text(path, "two")
    assert path.read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(path) as temporary:
        temporary.write_text("half")
        raise RuntimeError("stopped")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_a_new_file_honours_the_umask(tmp_path, umask_022):
    path = tmp_path / "new.txt"
    atomic_write_text(path, "x")
    assert mode(path) == 0o644


def test_an_existing_file_keeps_its_mode(tmp_path, umask_022):
    for wanted in (0o644, 0o600, 0o664, 0o755):
        path = tmp_path / f"m{wanted:o}.txt"
        path.write_text("old")
        os.chmod(path, wanted)
        atomic_write_text(path, "new")
        assert path.read_text() == "new" and mode(path) == wanted


def test_a_symlink_is_written_through_and_stays_a_link(tmp_path):
    target = tmp_path / "data" / "real.csv"
    target.parent.mkdir()
    target.write_text("old")
    os.chmod(target, 0o640)
    link = tmp_path / "link.csv"
    link.symlink_to(os.path.relpath(target, tmp_path))
    atomic_write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new" and mode(target) == 0o640
    # no temporary left beside the link or the target
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "link.csv"]
    assert sorted(p.name for p in target.parent.iterdir()) == ["real.csv"]


def test_a_dangling_symlink_creates_its_target(tmp_path):
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "later.csv")
    atomic_write_text(link, "new")
    assert link.is_symlink() and (tmp_path / "later.csv").read_text() == "new"


def test_a_device_is_written_directly_not_replaced(tmp_path, make_device):
    null = make_device(tmp_path, "null", 3)
    before = os.stat(null)
    atomic_write_text(null, "discarded\n")
    after = os.stat(null)
    assert stat.S_ISCHR(after.st_mode) and after.st_ino == before.st_ino
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null"]


def test_a_full_device_raises_an_os_error_naming_it(tmp_path, make_device):
    full = make_device(tmp_path, "full", 7)
    with pytest.raises(OSError, match="full"):
        atomic_write_text(full, "x" * 100_000)
    assert stat.S_ISCHR(os.stat(full).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full"]


def test_a_fifo_is_written_directly(tmp_path):
    import threading

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    received = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_text()))
    reader.start()
    atomic_write_text(fifo, "through the pipe")
    reader.join()  # the write returned, so the reader has its EOF: no clock needed
    assert received == ["through the pipe"] and stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_a_directory_is_refused(tmp_path):
    with pytest.raises(IsADirectoryError, match=str(tmp_path)):
        atomic_write_text(tmp_path, "x")
    assert tmp_path.is_dir()


# --- check_outputs ----------------------------------------------------------------------------
def test_an_output_that_is_an_input_is_refused(tmp_path, monkeypatch):
    plan = tmp_path / "p.csv"
    plan.write_text("plan")
    monkeypatch.chdir(tmp_path)
    for same in (plan, "p.csv", "./p.csv", "sub/../p.csv"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        with pytest.raises(atomic.OutputError, match=r"PLAN\.csv") as caught:
            atomic.check_outputs([("--per-slot", same)], inputs=[("PLAN.csv", plan)])
        assert caught.value.option == "--per-slot" and str(same) in str(caught.value)
    link = tmp_path / "link.csv"
    link.symlink_to(plan)
    hard = tmp_path / "hard.csv"
    os.link(plan, hard)
    for alias in (link, hard):
        with pytest.raises(atomic.OutputError, match="same file"):
            atomic.check_outputs([("-o", alias)], inputs=[("--scenario", plan)])
    atomic.check_outputs(
        [("-o", tmp_path / "other.csv")], inputs=[("PLAN.csv", plan), ("--x", None)]
    )


def test_two_outputs_may_not_be_one_file(tmp_path, make_device):
    null = make_device(tmp_path, "null", 3)
    with pytest.raises(atomic.OutputError, match="-o") as caught:
        atomic.check_outputs([("-o", tmp_path / "p.csv"), ("--history", tmp_path / "p.csv")])
    assert caught.value.option == "--history"
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "p.csv")  # dangling: both name p.csv
    with pytest.raises(atomic.OutputError, match="same file"):
        atomic.check_outputs([("-o", tmp_path / "p.csv"), ("--history", link)])
    atomic.check_outputs([("-o", null), ("--history", null)])  # a device: no file lost


def test_an_output_that_cannot_be_written_is_refused_up_front(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    with pytest.raises(atomic.OutputError, match="not a directory"):
        atomic.check_outputs([("-o", afile / "p.csv")])
    with pytest.raises(atomic.OutputError, match="empty"):
        atomic.check_outputs([("-o", "")])
    with pytest.raises(atomic.OutputError, match="is a directory"):
        atomic.check_outputs([("-o", tmp_path)])
    with pytest.raises(atomic.OutputError, match="not a directory"):
        atomic.check_outputs(directories=[("--out", afile)])
    atomic.check_outputs([("-o", tmp_path / "new" / "deeper" / "p.csv")])  # created on writing
    atomic.check_outputs(directories=[("--out", tmp_path / "run")])


def test_a_read_only_directory_is_refused_up_front(tmp_path, monkeypatch):
    locked = tmp_path / "locked"
    locked.mkdir()
    os.chmod(locked, 0o555)
    if os.geteuid() == 0:  # root may write anywhere: pretend the directory is read-only
        real = os.access
        monkeypatch.setattr(
            os, "access", lambda p, m, **k: False if os.fspath(p) == str(locked) else real(p, m)
        )
    try:
        with pytest.raises(atomic.OutputError, match="not writable"):
            atomic.check_outputs([("-o", locked / "p.csv")])
        with pytest.raises(atomic.OutputError, match="not writable"):
            atomic.check_outputs(directories=[("--out", locked / "run")])
    finally:
        os.chmod(locked, 0o755)
