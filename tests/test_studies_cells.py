"""A study never counts a broken cell: cell files are checked when read, one study process per
directory (a lock), and `study security` refuses a cell it cannot check."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from model.scenario import Scenario
from studies.grid import (
    Cell,
    CellResult,
    Execution,
    finished_cells,
    load_row,
    prepare_study_dir,
    run_grid,
)
from studies.methods import run_cell
from studies.presets import method_settings
from studies.security import run_security

ROOT = Path(__file__).resolve().parents[1]
CELLS = [Cell("m", "noma", "paper", seed) for seed in range(3)]
QUIET = Execution(progress=False)


def _counting(calls):
    def count(cell, config, scenario_toml):
        calls.append(cell.key)
        return CellResult({"value": cell.seed * 2, "no_plan": ""}, {"plan.csv": "slot\n0\n"})

    return count


def _finished_study(tmp_path):
    study = prepare_study_dir(tmp_path / "study", Scenario(), {})
    calls = []
    run_grid(CELLS, _counting(calls), study, {}, QUIET)
    assert len(calls) == 3
    return study


def _truncate(path: Path) -> None:
    path.write_text(path.read_text()[:40])


def _drop_row(path: Path) -> None:
    record = json.loads(path.read_text())
    del record["row"]
    path.write_text(json.dumps(record))


def _drop_plan(path: Path) -> None:
    (path.parent / path.name.replace(".json", ".plan.csv")).unlink()


BREAKAGES = {
    "truncated": (_truncate, "not complete JSON"),
    "empty": (lambda path: path.write_text(""), "is empty"),
    "empty-object": (lambda path: path.write_text("{}"), "lacks cell, row, files"),
    "no-row": (_drop_row, "lacks row"),
    "not-an-object": (lambda path: path.write_text("[1, 2]"), "not a cell record"),
    "plan-missing": (_drop_plan, "plan.csv is missing"),
}


@pytest.mark.parametrize("breakage", list(BREAKAGES))
def test_a_broken_cell_file_is_named_and_recomputed(tmp_path, capsys, breakage):
    study = _finished_study(tmp_path)
    broken = study / "cells" / f"{CELLS[1].key}.json"
    damage, problem = BREAKAGES[breakage]
    damage(broken)
    capsys.readouterr()
    calls = []
    rows = run_grid(CELLS, _counting(calls), study, {}, QUIET)
    assert calls == [CELLS[1].key]  # only the broken cell again
    assert [row["value"] for row in rows] == [0, 2, 4]
    err = capsys.readouterr().err
    assert str(broken) in err and problem in err and "recomputing" in err
    assert load_row(study, CELLS[1]) == {"value": 2, "no_plan": ""}  # whole again


@pytest.mark.parametrize("breakage", list(BREAKAGES))
def test_a_broken_cell_file_is_not_finished_and_load_row_names_it(tmp_path, capsys, breakage):
    from studies.grid import CellFileError

    study = _finished_study(tmp_path)
    broken = study / "cells" / f"{CELLS[1].key}.json"
    damage, problem = BREAKAGES[breakage]
    damage(broken)
    assert finished_cells(study) == [CELLS[0], CELLS[2]]
    assert str(broken) in capsys.readouterr().err
    with pytest.raises(CellFileError, match=problem) as error:
        load_row(study, CELLS[1])
    assert str(broken) in str(error.value)


def test_a_cell_file_holding_another_cell_is_broken(tmp_path, capsys):
    study = _finished_study(tmp_path)
    cells = study / "cells"
    (cells / f"{CELLS[0].key}.json").write_text((cells / f"{CELLS[2].key}.json").read_text())
    calls = []
    rows = run_grid(CELLS, _counting(calls), study, {}, QUIET)
    assert calls == [CELLS[0].key] and [row["value"] for row in rows] == [0, 2, 4]
    assert "holds another cell" in capsys.readouterr().err


# --- the lock ----------------------------------------------------------------------------------
_HOLDER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from model.scenario import Scenario
    from studies.grid import Cell, CellResult, Execution, prepare_study_dir, run_grid

    study, gate = Path(sys.argv[1]), Path(sys.argv[2])

    def wait(cell, config, scenario_toml):
        (gate.parent / "started").write_text("")
        while not gate.exists():
            time.sleep(0.02)
        return CellResult({"value": cell.seed})

    prepare_study_dir(study, Scenario(), {})
    cells = [Cell("m", "noma", "paper", s) for s in range(3)]
    run_grid(cells, wait, study, {}, Execution(progress=False))
    """
)


def _start_holder(tmp_path):
    study = tmp_path / "study"
    gate = tmp_path / "gate"
    process = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(study), str(gate)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    while not (tmp_path / "started").exists():  # no clock: the holder either starts or exits
        assert process.poll() is None, process.communicate()
        time.sleep(0.02)
    return process, study, gate


def test_a_second_process_on_the_same_study_refuses_naming_the_holder(tmp_path):
    process, study, gate = _start_holder(tmp_path)
    try:
        calls = []
        with pytest.raises(RuntimeError, match=rf"pid {process.pid}\b") as error:
            run_grid(CELLS, _counting(calls), study, {}, QUIET)
        from studies.grid import StudyLockedError

        assert isinstance(error.value, StudyLockedError) and str(study) in str(error.value)
        assert calls == []  # nothing computed twice
        with pytest.raises(StudyLockedError):  # run_study takes it before touching the config
            from studies.grid import run_study

            run_study(study, Scenario(), {"another": 1}, CELLS, _counting(calls), QUIET)
        assert json.loads((study / "config.json").read_text()) == {}
    finally:
        gate.write_text("")
        _, err = process.communicate()
    assert process.returncode == 0, err
    assert not (study / "study.lock").exists()  # released on exit
    calls = []
    assert [r["value"] for r in run_grid(CELLS, _counting(calls), study, {}, QUIET)] == [
        0,
        1,
        2,
    ]
    assert calls == []


def test_a_stale_lock_of_a_killed_process_is_taken_over(tmp_path, capsys):
    process, study, _ = _start_holder(tmp_path)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert (study / "study.lock").read_text().strip() == str(process.pid)  # left behind
    calls = []
    rows = run_grid(CELLS, _counting(calls), study, {}, QUIET)
    assert [row["value"] for row in rows] == [0, 2, 4]
    err = capsys.readouterr().err
    assert f"pid {process.pid}" in err and "no longer runs" in err and "taking" in err
    assert not (study / "study.lock").exists()


def test_the_lock_is_released_on_an_exception(tmp_path):
    study = prepare_study_dir(tmp_path / "study", Scenario(), {})

    def fail(cell, config, scenario_toml):
        raise RuntimeError("cell failed")

    with pytest.raises(RuntimeError, match="cell failed"):
        run_grid(CELLS, fail, study, {}, QUIET)
    assert not (study / "study.lock").exists()
    calls = []
    run_grid(CELLS, _counting(calls), study, {}, QUIET)
    assert len(calls) == 3


# --- study security ----------------------------------------------------------------------------
SECURITY_CELLS = [
    Cell("local", "none"),
    Cell("fly-and-serve", "tdma"),
    Cell("fly-and-serve", "noma"),
    Cell("fly-and-serve", "noma", "random-1"),
]


def _security_study(tmp_path):
    config = {"preset": "quick", "methods": method_settings("quick", ["local", "fly-and-serve"])}
    study = prepare_study_dir(tmp_path / "study", Scenario(), config)
    run_grid(SECURITY_CELLS, run_cell, study, config, QUIET)
    return study


def test_security_refuses_a_cell_whose_plan_is_missing(tmp_path):
    study = _security_study(tmp_path)
    missing = study / "cells" / f"{SECURITY_CELLS[2].key}.plan.csv"
    missing.unlink()
    with pytest.raises(ValueError, match="cannot be checked") as error:
        run_security(study, samples=20, echo=lambda *_: None)
    assert SECURITY_CELLS[2].key in str(error.value) and "plan.csv is missing" in str(error.value)
    assert not (study / "security.csv").exists()


def test_security_refuses_a_broken_cell_file(tmp_path):
    study = _security_study(tmp_path)
    broken = study / "cells" / f"{SECURITY_CELLS[1].key}.json"
    _truncate(broken)
    with pytest.raises(ValueError, match="cannot be checked") as error:
        run_security(study, samples=20, echo=lambda *_: None)
    assert str(broken) in str(error.value) and "not complete JSON" in str(error.value)


def test_security_checks_every_cell_and_names_those_without_a_plan(tmp_path):
    study = _security_study(tmp_path)
    no_plan = Cell("sca", "noma")
    from studies.grid import _store

    _store(study, no_plan, CellResult({**no_plan.describe(), "no_plan": "no feasible start"}))
    lines = []
    table = run_security(study, samples=20, echo=lines.append)
    assert len(table) == len(SECURITY_CELLS)  # every cell with a plan is a row
    named = [line for line in lines if no_plan.key in line]
    assert named and "no feasible start" in named[0]
