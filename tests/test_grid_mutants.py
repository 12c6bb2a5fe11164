"""studies/grid.py beyond the study tests: the cell's identity, the backends' set-up and the
checks of a stored cell file (the behaviours mutation testing found unpinned, docs/mutation.md)."""

import concurrent.futures
import dataclasses
import json
import os
import re
import sys
import types
from typing import ClassVar

import pytest

from model import processes
from model.scenario import Scenario, with_random_users
from studies import grid
from studies.grid import (
    Cell,
    CellResult,
    Execution,
    StudyConfigError,
    prepare_study_dir,
    run_grid,
)

QUIET = Execution(progress=False)


def _value(cell, config, scenario_toml):
    """A module-level cell function, so that worker processes can import it."""
    row = {"value": cell.seed * 2, "threads": os.environ.get("OMP_NUM_THREADS")}
    return CellResult(row | ({"k": config["k"]} if "k" in config else {}))


# --- the cell's identity -------------------------------------------------------------------
def test_a_key_keeps_only_file_name_safe_characters():
    cell = Cell("a/b c", "noma", "random-3", 2, (("x", 1e20), ("y", -0.5)))
    assert cell.key == "a-b-c_noma_random-3_seed2_x=1e+20_y=-0.5"
    assert Cell("m", "tdma").key == "m_tdma_paper_seed0"


def test_the_judged_scheme_of_a_schemeless_cell_is_noma():
    assert [Cell("m", s).judged_scheme for s in ("none", "noma", "tdma")] == [
        "noma",
        "noma",
        "tdma",
    ]


def test_describe_gives_the_cell_and_its_overrides_as_columns():
    cell = Cell("sca", "tdma", "random-1", 4, (("task_bits", 5e7),))
    assert cell.describe() == {
        "method": "sca",
        "scheme": "tdma",
        "layout": "random-1",
        "seed": 4,
        "task_bits": 5e7,
    }


def test_a_record_without_overrides_is_a_cell_without_them():
    assert Cell.from_record({"method": "m", "scheme": "noma"}) == Cell("m", "noma")
    cell = Cell.from_record({"method": "m", "scheme": "noma", "overrides": [["task_bits", 1.0]]})
    assert cell.overrides == (("task_bits", 1.0),) and hash(cell) == hash(Cell(**vars(cell)))


def test_an_override_of_the_papers_own_user_count_keeps_the_paper_layout(scenario):
    cell = Cell("m", "noma", "paper", 0, (("num_users", scenario.num_users),))
    assert cell.scenario(scenario) == scenario


def test_overrides_apply_before_the_random_layout(scenario):
    cell = Cell("m", "noma", "random-2", 0, (("eve_radius_m", 150.0), ("num_users", 7)))
    built = cell.scenario(scenario)
    base = dataclasses.replace(scenario, eve_radius_m=150.0)
    assert built == with_random_users(base, 2, 7)
    distance = ((built.users_xy - built.eve_centre) ** 2).sum(axis=1) ** 0.5
    assert built.num_users == 7 and (distance > 150.0).all()


@pytest.mark.parametrize("name", ["random-3x", "random-", "Random-3", "random--1", "paper "])
def test_a_layout_name_that_is_not_paper_or_random_seed_is_refused(scenario, name):
    with pytest.raises(ValueError, match=r"allowed 'paper' or 'random-<seed>'") as error:
        Cell("m", "noma", name).scenario(scenario)
    assert repr(name) in str(error.value)


def test_the_paper_layout_refuses_another_user_count_naming_the_cell(scenario):
    cell = Cell("m", "noma", "paper", 0, (("num_users", 3),))
    with pytest.raises(ValueError, match="needs a random layout") as error:
        cell.scenario(scenario)
    assert cell.key in str(error.value) and f"has {scenario.num_users} users" in str(error.value)


# --- the study directory -------------------------------------------------------------------
def test_a_study_of_another_scenario_is_refused(tmp_path, scenario):
    prepare_study_dir(tmp_path, scenario, {"a": 1})
    other = dataclasses.replace(scenario, task_bits=scenario.task_bits * 2)
    with pytest.raises(StudyConfigError, match="another scenario"):
        prepare_study_dir(tmp_path, other, {"a": 1})


def test_a_config_change_names_every_changed_key_sorted(tmp_path, scenario):
    prepare_study_dir(tmp_path, scenario, {"b": 1, "a": 1, "c": 1})
    with pytest.raises(StudyConfigError, match=r"differs in: a, b\)"):
        prepare_study_dir(tmp_path, scenario, {"b": 2, "a": 2, "c": 1})
    stored = json.loads((tmp_path / "config.json").read_text())
    assert stored == {"a": 1, "b": 1, "c": 1}  # the refused configuration is not written


def test_bad_backend_and_worker_counts_are_refused_when_the_execution_is_made():
    message = r"^Execution\.backend = 'dask' is not allowed; allowed: local, ray$"
    with pytest.raises(ValueError, match=message):
        Execution(backend="dask")
    for workers in (0, -1, 1.5, True, "2"):
        message = rf"^Execution\.workers = {re.escape(repr(workers))} is not allowed; allowed: an "
        with pytest.raises(ValueError, match=message + r"integer >= 1$"):
            Execution(workers=workers, backend="ray")
    assert Execution(workers=3, backend="ray", address="x:1", progress=False).workers == 3


def test_run_grid_refuses_settings_that_are_not_an_execution(tmp_path, scenario):
    study = prepare_study_dir(tmp_path, scenario, {})
    for execution in (2, {}, None):
        message = rf"^run_grid's execution = {re.escape(repr(execution))} is not allowed; allowed"
        with pytest.raises(TypeError, match=message):
            run_grid([Cell("m", "noma")], _value, study, {}, execution)
    with pytest.raises(TypeError, match="unexpected keyword argument 'workers'"):
        run_grid([Cell("m", "noma")], _value, study, {}, workers=2)  # the old loose keywords
    assert grid.finished_cells(study) == []  # nothing ran


def test_a_repeated_cell_runs_once(tmp_path, scenario):
    study = prepare_study_dir(tmp_path, scenario, {})
    calls = []

    def count(cell, config, scenario_toml):
        calls.append(cell)
        assert scenario_toml == (study / "scenario.toml").read_text()
        return CellResult({"value": 1})

    cells = [Cell("m", "noma"), Cell("m", "noma")]
    assert run_grid(cells, count, study, {}, QUIET) == [{"value": 1}]
    assert calls == [Cell("m", "noma")]


# --- workers: one thread each --------------------------------------------------------------
class _InlinePool:
    """A stand-in for `ProcessPoolExecutor` that runs each task at once in this process, so that
    the pool's set-up is checked in milliseconds (tests/test_studies_run.py runs real workers)."""

    made: ClassVar[list] = []

    def __init__(self, max_workers, mp_context, initializer):
        self.settings = (max_workers, mp_context.get_start_method())
        self.environment = {name: os.environ.get(name) for name in grid._ONE_THREAD}
        self.initializer = initializer
        self.cancelled = 0
        _InlinePool.made.append(self)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, function, *args):
        future = concurrent.futures.Future()
        try:
            future.set_result(function(*args))
        except Exception as error:  # a worker's exception reaches the caller via its future
            future.set_exception(error)
        original = future.cancel

        def cancel():
            self.cancelled += 1
            return original()

        future.cancel = cancel
        return future


def test_worker_processes_are_spawned_on_one_thread_each(tmp_path, scenario, monkeypatch):
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _InlinePool)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    _InlinePool.made.clear()
    study = prepare_study_dir(tmp_path, scenario, {})
    cells = [Cell("m", "noma", "paper", seed) for seed in range(3)]
    rows = run_grid(cells, _value, study, {}, Execution(workers=2, progress=False))
    assert [row["value"] for row in rows] == [0, 2, 4]
    (pool,) = _InlinePool.made
    assert pool.settings == (2, "spawn") and pool.initializer is grid._one_thread_worker
    assert pool.environment == grid._ONE_THREAD  # the workers inherit one thread each
    assert "OMP_NUM_THREADS" not in os.environ  # and this process gets its own back


def test_a_failing_worker_cancels_the_cells_not_started(tmp_path, scenario, monkeypatch):
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _InlinePool)
    _InlinePool.made.clear()
    study = prepare_study_dir(tmp_path, scenario, {})

    def fail(cell, config, scenario_toml):
        raise RuntimeError(f"cell {cell.seed} failed")

    cells = [Cell("m", "noma", "paper", s) for s in range(3)]
    with pytest.raises(RuntimeError, match="failed"):
        run_grid(cells, fail, study, {}, Execution(workers=2, progress=False))
    assert _InlinePool.made[0].cancelled == 3


def test_the_one_thread_environment_restores_what_was_there(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "8")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    with grid._one_thread_environment():
        assert all(os.environ[name] == "1" for name in grid._ONE_THREAD)
    assert os.environ["OMP_NUM_THREADS"] == "8" and "MKL_NUM_THREADS" not in os.environ


def test_a_worker_sets_one_thread_for_numpy_and_torch(monkeypatch):
    import torch

    for name in grid._ONE_THREAD:
        monkeypatch.delenv(name, raising=False)
    threads = torch.get_num_threads()
    try:
        grid._one_thread_worker()
        assert torch.get_num_threads() == 1
        assert all(os.environ[name] == "1" for name in grid._ONE_THREAD)
    finally:
        torch.set_num_threads(threads)


def test_the_process_ids_a_lock_may_name(tmp_path):
    assert processes.process_runs(os.getpid())
    assert not processes.process_runs(2**70)  # no such pid: os.kill overflows
    handle = os.open(tmp_path / "lock", os.O_RDWR | os.O_CREAT)
    try:
        assert processes._read_pid(handle) is None
        os.write(handle, b"1234\n")
        assert processes._read_pid(handle) == 1234
        os.lseek(handle, 0, os.SEEK_SET)
        os.write(handle, b"12x4\n")
        assert processes._read_pid(handle) is None
    finally:
        os.close(handle)


# --- Ray, through a stand-in module --------------------------------------------------------
class _Reference:
    """A finished task's result (hashable, as Ray's object references are)."""

    def __init__(self, value):
        self.value = value


class _FakeRay(types.ModuleType):
    """What `_execute_on_ray` uses of Ray, run in this process, recording how it was called."""

    def __init__(self, initialized=False):
        super().__init__("ray")
        self.initialized = initialized
        self.calls = []

    def is_initialized(self):
        return self.initialized

    def init(self, **kwargs):
        self.calls.append(("init", kwargs))
        self.initialized = True

    def shutdown(self):
        self.calls.append(("shutdown", {}))
        self.initialized = False

    def remote(self, num_cpus):
        self.calls.append(("remote", {"num_cpus": num_cpus}))
        ray = self

        class Remote:
            def __init__(self, function):
                self.function = function

            def remote(self, *args):
                ray.calls.append(("task", {}))
                return _Reference(self.function(*args))

        return Remote

    def wait(self, references, num_returns):
        self.calls.append(("wait", {"num_returns": num_returns}))
        return references[-1:], references[:-1]  # the last submitted first

    def get(self, reference):
        return reference.value


def test_the_ray_backend_starts_ray_with_one_thread_and_stops_it(tmp_path, scenario, monkeypatch):
    fake = _FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    study = prepare_study_dir(tmp_path, scenario, {})
    cells = [Cell("m", "noma", "paper", seed) for seed in range(3)]
    execution = Execution(workers=2, backend="ray", progress=False)
    rows = run_grid(cells, _value, study, {"k": 7}, execution)
    assert rows == [{"value": 2 * seed, "threads": "1", "k": 7} for seed in range(3)]
    init = fake.calls[0]
    assert init == (
        "init",
        {
            "address": None,
            "num_cpus": 2,
            "include_dashboard": False,
            "log_to_driver": False,
            "runtime_env": {"env_vars": grid._ONE_THREAD},
        },
    )
    assert ("remote", {"num_cpus": 1}) in fake.calls
    assert fake.calls.count(("wait", {"num_returns": 1})) == 3
    assert fake.calls[-1] == ("shutdown", {}) and not fake.initialized


def test_the_ray_backend_joins_a_cluster_and_leaves_it_running(tmp_path, scenario, monkeypatch):
    fake = _FakeRay(initialized=True)
    monkeypatch.setitem(sys.modules, "ray", fake)
    study = prepare_study_dir(tmp_path, scenario, {})
    run_grid([Cell("m", "noma")], _value, study, {}, Execution(backend="ray", progress=False))
    assert "init" not in [name for name, _ in fake.calls] and fake.initialized
    fake = _FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    execution = Execution(backend="ray", address="x:1", progress=False)
    run_grid([Cell("m", "tdma")], _value, study, {}, execution)
    assert fake.calls[0][1]["address"] == "x:1" and fake.calls[0][1]["num_cpus"] is None


def test_the_ray_backend_without_ray_says_how_to_install_it(tmp_path, scenario, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    study = prepare_study_dir(tmp_path, scenario, {})
    message = r"^the Ray backend needs Ray: pip install 'uavmec\[ray\]' \(or pip install ray\)$"
    with pytest.raises(RuntimeError, match=message):
        run_grid([Cell("m", "noma")], _value, study, {}, Execution(backend="ray", progress=False))


def test_a_scenario_passes_to_the_cell_as_the_studys_toml(tmp_path):
    scenario = with_random_users(Scenario(), 4)
    study = prepare_study_dir(tmp_path, scenario, {})
    seen = []
    run_grid(
        [Cell("m", "noma")],
        lambda cell, config, toml: seen.append((config, toml)) or CellResult({}),
        study,
        {"k": 1},
        QUIET,
    )
    from model.scenario_file import scenario_to_toml

    assert seen == [({"k": 1}, scenario_to_toml(scenario))]


# --- files as written ----------------------------------------------------------------------
def test_the_study_files_are_indented_sorted_json(tmp_path, scenario):
    # Readable and diffable: one key a line, in order, whatever order the caller used.
    config = {"b": [1, 2], "a": {"y": 1, "x": 2}}
    study = prepare_study_dir(tmp_path / "s", scenario, config)
    assert (study / "cells").is_dir()
    assert (study / "config.json").read_text() == json.dumps(
        config, indent=2, sort_keys=True
    ) + "\n"
    cell = Cell("m", "noma")
    grid._store(study, cell, CellResult({"value": 1}, {"plan.csv": "x\n"}))
    record = {"cell": dataclasses.asdict(cell), "row": {"value": 1}, "files": ["plan.csv"]}
    assert (study / "cells" / f"{cell.key}.json").read_text() == json.dumps(record, indent=2) + "\n"
    assert (study / "cells" / f"{cell.key}.plan.csv").read_text() == "x\n"


def test_a_key_only_one_configuration_has_is_a_change(tmp_path, scenario):
    prepare_study_dir(tmp_path, scenario, {"a": 1})
    with pytest.raises(StudyConfigError, match=r"differs in: b\)"):
        prepare_study_dir(tmp_path, scenario, {"a": 1, "b": 2})


def test_an_empty_cell_file_is_named_empty(tmp_path, scenario):
    study = prepare_study_dir(tmp_path, scenario, {})
    cell = Cell("m", "noma")
    (study / "cells" / f"{cell.key}.json").write_text("  \n")
    with pytest.raises(grid.CellFileError, match=r": is empty; run the study again"):
        grid.load_row(study, cell)


def test_run_study_passes_the_config_and_the_execution_settings(
    tmp_path, scenario, monkeypatch, capsys
):
    cells = [Cell("m", "noma", "paper", 1)]
    study, rows = grid.run_study(tmp_path / "s", scenario, {"k": 3}, cells, _value, QUIET)
    assert rows == [{"value": 2, "threads": os.environ.get("OMP_NUM_THREADS"), "k": 3}]
    assert json.loads((study / "config.json").read_text()) == {"k": 3}
    assert capsys.readouterr() == ("", "")  # no progress bar: progress=False reached run_grid
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _InlinePool)
    _InlinePool.made.clear()
    grid.run_study(
        tmp_path / "t", scenario, {}, cells, _value, Execution(workers=2, progress=False)
    )
    assert [pool.settings for pool in _InlinePool.made] == [(2, "spawn")]  # and the worker count


def test_a_lock_holder_is_asked_with_signal_0_only(monkeypatch):
    sent = []
    monkeypatch.setattr(os, "kill", lambda pid, signal: sent.append((pid, signal)))
    assert processes.process_runs(4321) and sent == [(4321, 0)]

    def refuse(pid, signal):
        raise PermissionError  # another user's process: it runs

    monkeypatch.setattr(os, "kill", refuse)
    assert processes.process_runs(4321)

    def gone(pid, signal):
        raise ProcessLookupError

    monkeypatch.setattr(os, "kill", gone)
    assert not processes.process_runs(4321)


def test_a_worker_without_torch_still_starts(monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch raises ImportError
    for name in grid._ONE_THREAD:
        monkeypatch.delenv(name, raising=False)
    grid._one_thread_worker()
    assert all(os.environ[name] == "1" for name in grid._ONE_THREAD)


def _echo(cell, config, scenario_toml):
    return CellResult({"config": config, "toml": scenario_toml})


def test_a_ray_task_gets_the_cell_the_config_and_the_scenario(tmp_path, scenario, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", _FakeRay())
    study = prepare_study_dir(tmp_path, scenario, {"k": 1})
    execution = Execution(backend="ray", progress=False)
    rows = run_grid([Cell("m", "noma")], _echo, study, {"k": 1}, execution)
    assert rows == [{"config": {"k": 1}, "toml": (study / "scenario.toml").read_text()}]


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ('{"cell": ', "line 1 column 10; truncated?)"),
        ("[1]", "holds a JSON list, not a cell record"),
        ('{"cell": {}, "row": [], "files": []}', "its row is a JSON list, not a dict"),
    ],
)
def test_a_broken_record_says_what_it_holds(tmp_path, scenario, text, problem):
    study = prepare_study_dir(tmp_path, scenario, {})
    cell = Cell("m", "noma")
    (study / "cells" / f"{cell.key}.json").write_text(text)
    with pytest.raises(grid.CellFileError, match=re.escape(problem)):
        grid.load_row(study, cell)


def test_two_cells_with_the_same_key_do_not_take_each_others_results(tmp_path, scenario):
    # "a b" and "a-b" both become the key a-b_...: the record names the cell it holds.
    study = prepare_study_dir(tmp_path, scenario, {})
    first, second = Cell("a b", "noma"), Cell("a-b", "noma")
    assert first.key == second.key
    grid._store(study, first, CellResult({"value": 1}))
    with pytest.raises(grid.CellFileError, match="holds another cell"):
        grid.load_row(study, second)
    assert grid.load_row(study, first) == {"value": 1}


def _write_record(study, cell, row, files):
    record = {"cell": dataclasses.asdict(cell), "row": row, "files": files}
    (study / "cells" / f"{cell.key}.json").write_text(json.dumps(record))


def test_a_record_whose_files_are_not_names_is_broken(tmp_path, scenario):
    study = prepare_study_dir(tmp_path, scenario, {})
    cell = Cell("m", "noma")
    _write_record(study, cell, {"value": 1}, [7])
    with pytest.raises(grid.CellFileError, match=r": its files are not all names; run"):
        grid.load_row(study, cell)


def test_a_row_that_says_a_plan_was_handed_over_needs_the_plan(tmp_path, scenario):
    study = prepare_study_dir(tmp_path, scenario, {})
    cell = Cell("m", "noma")
    _write_record(study, cell, {"value": 1, "no_plan": ""}, [])
    problem = ": its row says the method handed over a plan, but it lists no plan.csv; run"
    with pytest.raises(grid.CellFileError, match=re.escape(problem)):
        grid.load_row(study, cell)
    # A method that names why it has no plan, or a row without the column, needs none.
    for row in ({"value": 1, "no_plan": "diverged"}, {"value": 1}):
        _write_record(study, cell, row, [])
        assert grid.load_row(study, cell) == row


def test_the_progress_bar_counts_cells_and_says_what_it_resumes(tmp_path, scenario, capsys):
    study = prepare_study_dir(tmp_path, scenario, {})
    cells = [Cell("m", "noma", "paper", seed) for seed in range(3)]
    run_grid(cells[:1], _value, study, {}, Execution(progress=True), description="demo")
    out, first = capsys.readouterr()
    assert "resuming" not in out + first  # nothing was done before
    assert "demo: 100%" in first and "1/1" in first and "cell/s" in first
    run_grid(cells, _value, study, {}, Execution(progress=True), description="demo")
    out, err = capsys.readouterr()
    assert "resuming: 1 of 3 cells already done" in out
    assert "demo:  33%" in err and "1/3" in err and "3/3" in err
    run_grid(cells, _value, study, {}, Execution(progress=True), description="demo")
    assert "resuming" not in "".join(capsys.readouterr())  # nothing left to do
    run_grid(cells, _value, study, {}, QUIET)
    assert capsys.readouterr() == ("", "")


def test_a_stored_cell_of_another_cell_with_the_same_key_is_recomputed(tmp_path, scenario, capsys):
    study = prepare_study_dir(tmp_path, scenario, {})
    first, second = Cell("a b", "noma", "paper", 1), Cell("a-b", "noma", "paper", 1)
    run_grid([first], _value, study, {}, QUIET)
    assert run_grid([second], _value, study, {}, QUIET)[0]["value"] == 2
    assert "holds another cell" in capsys.readouterr().err
    assert grid.load_row(study, second)["value"] == 2


def test_a_worker_process_gets_the_cell_the_config_and_the_scenario(
    tmp_path, scenario, monkeypatch
):
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _InlinePool)
    study = prepare_study_dir(tmp_path, scenario, {"k": 1})
    rows = run_grid(
        [Cell("m", "noma")], _echo, study, {"k": 1}, Execution(workers=2, progress=False)
    )
    assert rows == [{"config": {"k": 1}, "toml": (study / "scenario.toml").read_text()}]


def test_the_progress_bar_is_shown_by_default_over_cells(tmp_path, scenario, capsys):
    study = prepare_study_dir(tmp_path, scenario, {})
    run_grid([Cell("m", "noma")], _value, study, {})
    assert "cells: 100%" in capsys.readouterr().err


def test_a_lock_file_that_is_not_a_pid_names_no_holder(tmp_path):
    handle = os.open(tmp_path / "lock", os.O_RDWR | os.O_CREAT)
    try:
        os.write(handle, b"\xff12\n")  # not ASCII: no pid, and no crash
        assert processes._read_pid(handle) is None
        # One pid, then padding: only the first 64 bytes are read, a pid's length many times.
        os.lseek(handle, 0, os.SEEK_SET)
        os.write(handle, b"7" + b" " * 63 + b"9")
        assert processes._read_pid(handle) == 7
    finally:
        os.close(handle)
