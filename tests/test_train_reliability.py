"""Issue 22 for training: one writer per run directory, a resumed run's files checked against its
start, the shipped runs never a default output and checked against their manifest, a full disk
found before the first episode and named, no stale temporaries, and the CLI's own words."""

import collections
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import drl.runs
from drl import CHECKPOINT_FILE, LOG_FILE, POLICY_FILE, DDPGConfig, load_agent, train
from drl.runs import LOCK_FILE, RunInUseError, check_shipped, file_sha256, run_lock
from model.atomic import atomic_path, atomic_write_text, remove_stale_temporaries
from model.scenario_file import save_scenario
from uavmec.cli import _new_run_dir

pytestmark = pytest.mark.usefixtures("one_torch_thread")
REPOSITORY = Path(__file__).resolve().parent.parent


# The `run` fixture (conftest.py) catches exceptions here: the tests read how a refusal ended.
CLI_CATCHES_EXCEPTIONS = True


def _refused(result, *phrases, code=1):
    """A refusal: the exit code, a message with every phrase, and no traceback."""
    assert result.exit_code == code, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output
    for phrase in phrases:
        assert phrase in result.output, (phrase, result.output)


def _quick(**changes):
    settings = dict(episodes=1, max_slots=8, checkpoint_every=1, learning_starts=8, seed=1)
    return DDPGConfig(**(settings | changes))


def _contents(folder: Path) -> dict:
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir()) if path.is_file()}


@pytest.fixture(scope="module")
def trained(tmp_path_factory, small):
    """A finished one-episode run, copied by the tests that change it."""
    out = tmp_path_factory.mktemp("trained") / "run"
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        train(small, "noma", _quick(), out, progress=False)
    finally:
        torch.set_num_threads(threads)
    return out


@pytest.fixture
def copied(trained, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    return out


@pytest.fixture
def small_file(small, tmp_path):
    path = tmp_path / "small.toml"
    save_scenario(small, path)
    return path


# --- A: one writer per training directory -------------------------------------------------------
def _hold_lock(path: Path):
    """Another process holding `path` as `run_lock` does (an flock, its pid in the file)."""
    code = (
        "import fcntl, os, sys, time\n"
        "handle = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644)\n"
        "fcntl.flock(handle, fcntl.LOCK_EX)\n"
        "os.write(handle, f'{os.getpid()}\\n'.encode())\n"
        "print('held', flush=True)\n"
        "time.sleep(60)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE)
    assert holder.stdout.readline().strip() == b"held"
    return holder


def test_a_second_training_on_a_locked_directory_is_refused(run, small_file, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    holder = _hold_lock(out / LOCK_FILE)
    try:
        result = run("train", "--scenario", small_file, "--episodes", 1, "--out", out)
    finally:
        holder.kill()
        holder.wait()
    _refused(result, str(out), f"pid {holder.pid}", "in use")
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]  # nothing of a run written


def test_a_lock_left_by_a_dead_process_is_taken_over_and_removed(tmp_path, capsys):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK_FILE).write_text(f"{dead.pid}\n")
    with run_lock(out) as path:
        assert path.read_text() == f"{os.getpid()}\n"
        with pytest.raises(RunInUseError, match=f"pid {os.getpid()}"), run_lock(out):
            pass
    assert f"pid {dead.pid}" in capsys.readouterr().err
    assert not (out / LOCK_FILE).exists()


class Refused(Exception):
    pass


def test_a_refused_run_leaves_no_directory_behind(tmp_path):
    out = tmp_path / "new" / "run"
    with pytest.raises(Refused), run_lock(out):
        assert (out / LOCK_FILE).exists()
        raise Refused
    assert not out.exists() and (tmp_path / "new").exists()


def test_train_refuses_a_study_directory(run, small_file, tmp_path):
    study = tmp_path / "study"
    (study / "cells").mkdir(parents=True)
    (study / "config.json").write_text('{"methods": ["sca"]}\n')
    (study / "scenario.toml").write_text("[system]\nnum_users = 2\n")
    before = _contents(study)
    result = run("train", "--scenario", small_file, "--episodes", 1, "--out", study)
    _refused(result, str(study), "study directory", "--out", code=2)
    assert _contents(study) == before and sorted(p.name for p in study.iterdir()) == [
        "cells", "config.json", "scenario.toml",
    ]  # fmt: skip


# --- B: a resume checks config.json and scenario.toml against the run's start -------------------
def _edit_config(out: Path) -> None:
    settings = json.loads((out / "config.json").read_text())
    settings["config"]["episodes"] = 5
    (out / "config.json").write_text(json.dumps(settings))


def _edit_scenario(out: Path) -> None:
    path = out / "scenario.toml"
    path.write_text(re.sub(r"(?m)^task_bits = .*$", "task_bits = 6e7", path.read_text()))


@pytest.mark.parametrize(
    ("edit", "phrases"),
    [
        (_edit_config, ("config.json: episodes is 5 but the run started with 1",)),
        (lambda out: (out / "config.json").write_text("{not json"), ("config.json: not JSON",)),
        (_edit_scenario, ("scenario.toml: task_bits is 60000000.0 but the run started with",)),
        (lambda out: (out / "scenario.toml").write_text("[system\n"), ("scenario.toml",)),
    ],
    ids=["config-edited", "config-not-json", "scenario-edited", "scenario-not-toml"],
)
def test_resume_refuses_a_changed_settings_file(run, copied, edit, phrases):
    edit(copied)
    before = _contents(copied)
    result = run("train", "--resume", "--out", copied, "--episodes", 2)
    _refused(result, *phrases)
    assert _contents(copied) == before  # no input changed, nothing half written


def test_resume_with_unchanged_files_goes_on(small, copied):
    resumed = train(small, "noma", _quick(episodes=2), copied, resume=True, progress=False)
    assert resumed.episodes == 2
    # config.json keeps the start; the next resume still finds it unchanged.
    assert json.loads((copied / "config.json").read_text())["config"]["episodes"] == 1
    train(small, "noma", _quick(episodes=2), copied, resume=True, progress=False)


# --- C: the shipped runs are never a default output, and are checked ----------------------------
def test_train_without_out_writes_a_new_directory_of_its_own(run, small_file, tmp_path,
                                                             monkeypatch):  # fmt: skip
    monkeypatch.chdir(tmp_path)
    result = run("train", "--scenario", small_file, "--episodes", 1, "--threads", 1)
    assert result.exit_code == 0, result.output
    (made,) = (tmp_path / "uavmec-runs").iterdir()
    assert re.fullmatch(r"ddpg-noma-seed0-\d{8}T\d{6}Z", made.name), made.name
    assert (made / POLICY_FILE).exists() and f"in uavmec-runs/{made.name}:" in result.output
    assert not (tmp_path / "runs").exists()
    # Runs started in the same second get names of their own: the next free number.
    monkeypatch.setattr(os.path, "lexists", lambda path: not str(path).endswith("-3"))
    assert re.fullmatch(r"ddpg-tdma-seed4-\d{8}T\d{6}Z-3", _new_run_dir("tdma", 4).name)


def test_an_existing_run_is_refused_unless_resume_or_force(run, copied):
    before = _contents(copied)
    result = run("train", "--out", copied, "--episodes", 1)
    _refused(result, str(copied), "--resume", "--force", code=2)
    assert _contents(copied) == before
    _refused(run("train", "--out", copied, "--resume", "--force"), "exclude", code=2)
    _refused(run("train", "--resume"), "--resume needs --out", code=2)


@pytest.mark.parametrize(
    "command",
    [("general", "finetune", "--episodes", 1), ("general", "train", "--dataset", ".")],
    ids=["finetune", "clone"],
)
def test_the_general_commands_refuse_an_existing_run_or_a_study(run, copied, tmp_path, command):
    before = _contents(copied)
    _refused(run(*command, "--out", copied), "holds a run", "--force", code=2)
    assert _contents(copied) == before
    (tmp_path / "study" / "cells").mkdir(parents=True)
    (tmp_path / "study" / "config.json").write_text("{}\n")
    _refused(run(*command, "--out", tmp_path / "study"), "study directory", code=2)


def test_force_starts_the_run_over(small, copied):
    (copied / "best_policy.pt").write_bytes(b"an older run's")
    again = train(small, "noma", _quick(seed=2), copied, overwrite=True, progress=False)
    assert again.episodes == 1 and load_agent(copied).config.seed == 2
    assert (copied / "best_policy.pt").read_bytes() != b"an older run's"


def _shipped_copy(tmp_path: Path, monkeypatch) -> Path:
    """A shipped run tree of one policy, with its manifest, as the loader's shipped root."""
    root = tmp_path / "runs"
    (root / "ddpg-noma-seed0").mkdir(parents=True)
    policy = root / "ddpg-noma-seed0" / POLICY_FILE
    shutil.copyfile(REPOSITORY / "runs" / "ddpg-noma-seed0" / POLICY_FILE, policy)
    listed = f"# a comment\n{file_sha256(policy)}  ddpg-noma-seed0/policy.pt\n"
    (root / "SHA256SUMS").write_text(listed)
    monkeypatch.setattr(drl.runs, "SHIPPED_RUNS_DIR", root)
    return policy


def test_a_shipped_policy_that_is_not_the_one_listed_is_refused(tmp_path, monkeypatch):
    policy = _shipped_copy(tmp_path, monkeypatch)
    expected = file_sha256(policy)
    assert load_agent(policy.parent).episodes > 0  # the listed file loads
    shutil.copyfile(REPOSITORY / "runs" / "ddpg-noma-seed1" / POLICY_FILE, policy)
    with pytest.raises(ValueError, match=f"{expected}.*ddpg-noma-seed0/policy.pt") as caught:
        load_agent(policy.parent)
    assert str(policy) in str(caught.value)
    # A file written beside the shipped ones later is not one of them.
    shutil.copyfile(REPOSITORY / "runs" / "ddpg-noma-seed0" / POLICY_FILE, policy)
    shutil.copyfile(policy, policy.parent / "best_policy.pt")
    with pytest.raises(ValueError, match="not a shipped file"):
        load_agent(policy.parent, best=True)
    check_shipped(tmp_path / "elsewhere.pt")  # outside the shipped root: not checked


def test_the_committed_manifest_lists_every_shipped_policy_as_it_is():
    root = REPOSITORY / "runs"
    listed = drl.runs._read_manifest(root / "SHA256SUMS")
    shipped = {path.relative_to(root).as_posix() for path in root.rglob("*.pt")}
    shipped -= {name for name in shipped if name.endswith(CHECKPOINT_FILE)}  # never committed
    assert shipped <= set(listed)
    for name, digest in listed.items():
        assert file_sha256(root / name) == digest, name


# --- D: a full disk -------------------------------------------------------------------------------
def test_a_full_disk_is_refused_before_training(run, small_file, tmp_path, monkeypatch):
    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(drl.runs.shutil, "disk_usage", lambda path: usage(10**6, 10**6, 999))
    out = tmp_path / "run"
    result = run("train", "--scenario", small_file, "--episodes", 1, "--out", out)
    _refused(result, str(out), "999 bytes free", "needs about")
    assert not out.exists()


def test_a_failed_checkpoint_write_names_its_file_and_keeps_the_policy(
    run, small_file, tmp_path, monkeypatch
):
    save = torch.save

    def full_disk(saved, path, *args, **kwargs):
        if CHECKPOINT_FILE in Path(path).name:
            raise RuntimeError("[enforce fail] PytorchStreamWriter failed writing file data/3")
        return save(saved, path, *args, **kwargs)

    monkeypatch.setattr(torch, "save", full_disk)
    out = tmp_path / "run"
    result = run("train", "--scenario", small_file, "--episodes", 1, "--out", out)
    _refused(result, f"{out / CHECKPOINT_FILE}: cannot be written", "policy.pt holds the actor")
    assert (out / POLICY_FILE).exists() and not (out / CHECKPOINT_FILE).exists()
    assert not list(out.glob(".*.tmp"))


def test_a_failed_log_write_names_the_log(run, small_file, tmp_path, monkeypatch):
    import csv

    def full_disk(self, rows):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(csv.DictWriter, "writerows", full_disk)
    out = tmp_path / "run"
    result = run("train", "--scenario", small_file, "--episodes", 1, "--out", out)
    _refused(result, f"{out / LOG_FILE}: No space left on device")
    assert not list(out.glob(".*.tmp"))


def test_a_failed_settings_write_names_the_file(run, small_file, tmp_path, monkeypatch):
    write_text = Path.write_text

    def full_disk(self, *args, **kwargs):
        if self.name.startswith(".config.json."):
            raise OSError(28, "No space left on device")
        return write_text(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full_disk)
    out = tmp_path / "run"
    result = run("train", "--scenario", small_file, "--episodes", 1, "--out", out)
    _refused(result, f"{out / 'config.json'}: No space left on device")
    assert not list(out.glob(".*.tmp")) and not (out / "config.json").exists()


# --- E: temporaries of a killed command -----------------------------------------------------------
def _dead_pid() -> int:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_stale_temporaries_of_a_target_are_removed_by_its_next_write(tmp_path):
    dead = _dead_pid()
    mine = os.getpid()
    names = {
        "dead": f".H.csv.{dead}.0123abcd.tmp",
        "mine": f".H.csv.{mine}.0123abcd.tmp",
        "old": ".H.csv.89abcdef.tmp",
        "fresh": ".H.csv.fedcba98.tmp",
        "other": f".G.csv.{dead}.0123abcd.tmp",
    }
    for name in names.values():
        (tmp_path / name).write_text("partial")
    hours_ago = time.time() - 7200
    os.utime(tmp_path / names["old"], (hours_ago, hours_ago))
    with atomic_path(tmp_path / "H.csv") as temporary:
        assert re.fullmatch(rf"\.H\.csv\.{mine}\.[0-9a-f]{{8}}\.tmp", temporary.name)
        temporary.write_text("done")
    left = {path.name for path in tmp_path.iterdir()}
    assert names["dead"] not in left and names["old"] not in left
    assert {names["mine"], names["fresh"], names["other"], "H.csv"} <= left
    assert remove_stale_temporaries(tmp_path, "G.csv") == [tmp_path / names["other"]]


def test_the_temporary_of_a_killed_writer_is_removed_by_the_next_run(small, copied):
    code = (
        "import os, signal, sys\n"
        "from model.atomic import atomic_path\n"
        "with atomic_path(sys.argv[1]) as temporary:\n"
        "    temporary.write_bytes(b'half a checkpoint')\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    killed = subprocess.run(
        [sys.executable, "-c", code, str(copied / CHECKPOINT_FILE)], cwd=REPOSITORY, check=False
    )
    assert killed.returncode == -signal.SIGKILL
    assert len(list(copied.glob(".checkpoint.pt.*.tmp"))) == 1
    train(small, "noma", _quick(episodes=2), copied, resume=True, progress=False)
    assert not list(copied.glob(".*.tmp"))


# --- F: no tracebacks, the CLI's words -----------------------------------------------------------
def test_a_checkpoint_without_its_scenario_entry_is_named(run, copied):
    saved = torch.load(copied / CHECKPOINT_FILE, weights_only=True)
    del saved["scenario"]
    torch.save(saved, copied / CHECKPOINT_FILE)
    before = _contents(copied)
    _refused(run("train", "--resume", "--out", copied), str(copied / CHECKPOINT_FILE), "scenario")
    assert _contents(copied) == before
    policy = torch.load(copied / POLICY_FILE, weights_only=True)
    del policy["scenario"]
    torch.save(policy, copied / POLICY_FILE)
    _refused(
        run("rollout", copied, "-o", copied.parent / "plan.csv"), "no scenario entry", "policy.pt"
    )


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (("--shield", "none", "--shaping"), "--shaping needs --shield safe"),
        (("--shield", "none", "--num-envs", "2"), "--num-envs 2 needs --shield safe"),
    ],
)
def test_option_conflicts_are_said_in_the_options_words(run, tmp_path, options, message):
    result = run("train", "--episodes", 1, "--out", tmp_path / "run", *options)
    _refused(result, message, code=2)
    assert "DDPGConfig" not in result.output and not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match=r"DDPGConfig\.reward_shaping needs shield"):
        DDPGConfig(shield="none", reward_shaping=True)  # the Python API's words, for Python


def test_resume_of_a_run_without_checkpoint_says_force(run, copied):
    (copied / CHECKPOINT_FILE).unlink()
    _refused(run("train", "--resume", "--out", copied), "without --resume and with --force")


def test_atomic_write_text_still_replaces(tmp_path):
    atomic_write_text(tmp_path / "a.txt", "one")
    atomic_write_text(tmp_path / "a.txt", "two")
    assert (tmp_path / "a.txt").read_text() == "two" and len(list(tmp_path.iterdir())) == 1
