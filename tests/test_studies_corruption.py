"""Studies never count a corrupted result and never leave a half-written one (issue 22).

runs.csv is read with types and checked cell by cell; a broken cell file (its plan included) is
not finished and is recomputed; cell files are strict JSON; `study tables` and `study security`
run in bounded memory; the commands that read a study take its lock; a full disk names its file
and keeps the old outputs; worker processes end with their study.
"""

import errno
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import studies.paired
from model.scenario import Scenario
from studies.grid import (
    Cell,
    CellResult,
    Execution,
    _store,
    finished_cells,
    load_row,
    prepare_study_dir,
    run_grid,
)
from studies.methods import run_cell
from studies.paired import BootstrapSettings, paired_comparison, read_runs
from studies.presets import method_settings
from studies.security import eavesdropper_positions, run_security

ROOT = Path(__file__).resolve().parents[1]
HEADER = (
    "method,scheme,layout,seed,cost,energy_J,delay_s,unfinished_bits,uav_energy_J,"
    "violations_speed,feasible,num_slots,solve_time_s,decision_time_us,training_time_s,no_plan"
)


def _row(method, scheme, layout, seed, cost, feasible="True", tail=",2000,0.1,,,") -> str:
    """A line of runs.csv as a study writes it (16 fields); `cost` and `feasible` as text."""
    return f"{method},{scheme},{layout},{seed},{cost},1.0,2.0,0.0,0.5,0,{feasible}{tail}"


def _runs_file(folder: Path, *rows: str) -> Path:
    """A runs.csv of fly-and-serve TDMA (one feasible run, one not), local and the rows given."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = [
        HEADER,
        _row("fly-and-serve", "tdma", "paper", 0, 120.5),
        _row("fly-and-serve", "tdma", "random-0", 0, 130.5, "False"),
        _row("local", "none", "paper", 0, 500.0),
        _row("local", "none", "random-0", 0, 500.0),
        *rows,
    ]
    path = folder / "runs.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _refused(run, study: Path, *words: str) -> str:
    before = (study / "runs.csv").read_bytes()
    result = run("study", "tables", "--study", study, "--reps", 100)
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    for word in words:
        assert word in result.output, result.output
    assert (study / "runs.csv").read_bytes() == before  # the input is never changed
    assert sorted(path.name for path in study.iterdir()) == ["runs.csv"]  # nothing written
    return result.output


# --- 1. runs.csv read with types --------------------------------------------------------------
def test_a_feasible_cell_that_is_neither_true_nor_false_is_refused(run, tmp_path):
    # "maybe" made the column text, where "False" is true: fly-and-serve showed 2/2 feasible.
    path = _runs_file(tmp_path / "s")
    path.write_text(path.read_text().replace(",False,2000,", ",maybe,2000,"))
    _refused(run, tmp_path / "s", str(path), "line 3", "feasible = 'maybe'", "True or False")


def test_with_booleans_the_infeasible_run_is_not_counted_feasible(run, tmp_path):
    study = tmp_path / "s"
    _runs_file(study)
    result = run("study", "tables", "--study", study, "--reps", 100)
    assert result.exit_code == 0, result.output
    summary = pd.read_csv(study / "summary.csv")
    row = summary[summary["method"] == "fly-and-serve"].iloc[0]
    assert (row["runs"], row["feasible_runs"]) == (2, 1)


def test_a_row_cut_short_is_refused_not_read_as_a_run(run, tmp_path):
    path = _runs_file(tmp_path / "s", "local,none,paper")
    _refused(run, tmp_path / "s", str(path), "line 6 has 3 fields; the header has 16")


@pytest.mark.parametrize("cost", ["inf", "-inf", "nan", "NaN", "cheap"])
def test_a_cost_that_is_not_a_finite_number_is_refused(run, tmp_path, cost):
    path = _runs_file(tmp_path / "s", _row("B", "noma", "paper", 0, cost))
    _refused(run, tmp_path / "s", str(path), "line 6", f"cost = '{cost}'")


def test_a_bad_number_or_seed_is_refused_naming_its_column(run, tmp_path):
    path = _runs_file(tmp_path / "s", _row("B", "noma", "paper", 0, 3.0).replace("1.0", "lots"))
    _refused(run, tmp_path / "s", str(path), "line 6", "energy_J = 'lots'", "not a number")
    path = _runs_file(tmp_path / "t", _row("B", "noma", "paper", 1.5, 3.0))
    _refused(run, tmp_path / "t", str(path), "line 6", "seed = '1.5'")


def test_a_run_without_a_plan_is_a_legitimate_row(tmp_path):
    # How a method that found no plan is recorded (studies.methods._no_plan_row): empty cost
    # and figures, feasible False, the reason in no_plan.
    line = "sca,noma,paper,0,,,,,,,False,,0.2,,,no feasible start"
    _runs_file(tmp_path / "s", line)
    runs = read_runs(tmp_path / "s")
    planless = runs[runs["method"] == "sca"].iloc[0]
    assert math.isnan(planless["cost"]) and not planless["feasible"]
    assert runs["feasible"].dtype == bool and runs["cost"].dtype == np.float64
    # A feasible run must have a cost.
    _runs_file(tmp_path / "t", line.replace("False", "True"))
    with pytest.raises(ValueError, match=r"line 6 but feasible is True"):
        read_runs(tmp_path / "t")


# --- 2. cell files, their plans included, checked and recomputed -------------------------------
CELLS = [Cell("m", "noma", "paper", seed) for seed in range(2)]
QUIET = Execution(progress=False)
PLAN = "slot,x_m,power_1_w\n0,1.0,0.5\n1,2.0,0.5\n2,3.0,\n"  # two slots, then the last position


def _planning(calls):
    def plan(cell, config, scenario_toml):
        calls.append(cell.key)
        row = {"value": cell.seed, "num_slots": 2, "no_plan": "", "decision_time_us": math.nan}
        return CellResult(row, {"plan.csv": PLAN})

    return plan


PLAN_DAMAGE = {
    "empty": ("", "plan.csv is empty"),
    "cut-inside-a-line": (PLAN[:-5], "ends inside a line"),
    "cut-at-a-line": (PLAN[: PLAN.index("2,3.0")], "has 2 rows; its cell has 2 slots, so 3"),
    "header-only": ("slot,x_m,power_1_w\n", "a header but no rows"),
    "short-row": (PLAN.replace("1,2.0,0.5", "1,2.0"), "has 2 fields on line 3"),
}


@pytest.mark.parametrize("damage", list(PLAN_DAMAGE))
def test_a_broken_plan_file_is_not_finished_and_a_rerun_recomputes_it(tmp_path, capsys, damage):
    study = prepare_study_dir(tmp_path / "study", Scenario(), {})
    calls = []
    run_grid(CELLS, _planning(calls), study, {}, QUIET)
    text, problem = PLAN_DAMAGE[damage]
    plan = study / "cells" / f"{CELLS[1].key}.plan.csv"
    plan.write_text(text)
    assert finished_cells(study) == CELLS[:1]
    assert problem in capsys.readouterr().err
    calls.clear()
    run_grid(CELLS, _planning(calls), study, {}, QUIET)
    assert calls == [CELLS[1].key]
    assert plan.read_text() == PLAN and finished_cells(study) == CELLS


def _security_study(tmp_path):
    config = {"preset": "quick", "methods": method_settings("quick", ["fly-and-serve"])}
    cells = [Cell("fly-and-serve", "tdma"), Cell("fly-and-serve", "noma")]
    study = prepare_study_dir(tmp_path / "study", Scenario(), config)
    run_grid(cells, run_cell, study, config, QUIET)
    return study, cells, config


def test_security_asks_for_a_rerun_only_where_the_rerun_recomputes(tmp_path):
    study, cells, config = _security_study(tmp_path)
    plan = study / "cells" / f"{cells[1].key}.plan.csv"
    plan.write_text(plan.read_text()[:-300])  # cut short, as a full disk leaves it
    with pytest.raises(ValueError, match="run the study that made it again") as error:
        run_security(study, samples=10, echo=lambda *_: None)
    assert str(plan) in str(error.value) and "ends inside a line" in str(error.value)
    run_grid(cells, run_cell, study, config, QUIET)  # the rerun the message asks for
    table = run_security(study, samples=10, echo=lambda *_: None)
    assert len(table) == 2


# --- 3. strict JSON ------------------------------------------------------------------------------
def _strict(text: str):
    def refuse(constant):
        raise AssertionError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def test_cell_files_are_strict_json_and_null_reads_back_as_nan(tmp_path):
    study = prepare_study_dir(tmp_path / "study", Scenario(), {"budget": math.nan})
    _strict((study / "config.json").read_text())
    run_grid(CELLS, _planning([]), study, {}, QUIET)
    text = (study / "cells" / f"{CELLS[0].key}.json").read_text()
    assert _strict(text)["row"]["decision_time_us"] is None and "NaN" not in text
    row = load_row(study, CELLS[0])
    assert math.isnan(row["decision_time_us"]) and row["value"] == 0


def test_json_text_writes_every_missing_number_as_null():
    from studies.files import json_text

    value = {"a": [math.inf, 1.5, np.float64("nan")], "b": (np.float32(2.0), -math.inf)}
    assert _strict(json_text(value)) == {"a": [None, 1.5, None], "b": [2.0, None]}


def test_an_old_cell_file_with_nan_is_still_read(tmp_path):
    study = prepare_study_dir(tmp_path / "study", Scenario(), {})
    _store(study, CELLS[0], CellResult({"value": 1, "t": 1.0}))
    path = study / "cells" / f"{CELLS[0].key}.json"
    path.write_text(path.read_text().replace("1.0", "NaN"))  # as the studies wrote it before
    assert math.isnan(load_row(study, CELLS[0])["t"])


# --- 4. bounded memory -------------------------------------------------------------------------
def test_the_pairs_of_many_seeds_take_memory_linear_in_the_runs():
    # 2000 seeds of A and B on one layout: comparing every run with every run took 2000^2
    # values per resample (gigabytes); now the peak is a few megabytes.
    seeds = 2000
    rng = np.random.default_rng(0)
    rows = [
        {"method": m, "scheme": "noma", "layout": "L0", "seed": s, "cost": c, "feasible": True}
        for m in "AB"
        for s, c in enumerate(rng.uniform(1.0, 2.0, size=seeds))
    ]
    tracemalloc.start()
    try:
        paired = paired_comparison(pd.DataFrame(rows), BootstrapSettings(reps=100))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 200e6, f"{peak / 1e6:.0f} MB"
    assert paired.iloc[0]["pairs"] == seeds
    assert 0.4 < paired.iloc[0]["probability_of_improvement"] < 0.6


def test_the_bootstrap_in_chunks_gives_the_same_intervals(monkeypatch):
    rng = np.random.default_rng(3)
    rows = [
        {
            "method": m,
            "scheme": "noma",
            "layout": f"L{i % 3}",
            "seed": i,
            "cost": c,
            "feasible": bool(c < 1.9),
        }
        for m in "AB"
        for i, c in enumerate(rng.choice([1.0, 1.5, 1.95], size=7))
    ]
    settings = BootstrapSettings(reps=300)
    whole = studies.paired.paired_tables(pd.DataFrame(rows), settings)
    monkeypatch.setattr(studies.paired, "_DRAW_BUDGET", 5)  # a chunk of one resample
    chunked = studies.paired.paired_tables(pd.DataFrame(rows), settings)
    pd.testing.assert_frame_equal(whole.paired, chunked.paired)
    pd.testing.assert_frame_equal(whole.normalised, chunked.normalised)


def test_the_positions_of_e_are_drawn_in_chunks_with_the_same_numbers():
    from studies.security import position_chunks

    scenario = Scenario()
    whole = eavesdropper_positions(scenario, np.random.default_rng(5), 1001)
    chunks = list(position_chunks(scenario, np.random.default_rng(5), 1001, chunk=100))
    assert max(len(chunk) for chunk in chunks[:-1]) == 100
    np.testing.assert_array_equal(np.concatenate(chunks), whole)


def test_too_many_samples_are_refused_up_front_naming_the_option(run, tmp_path):
    result = run("study", "security", "--study", tmp_path, "--samples", 100_000_000)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "--samples" in result.output and "100000000" in result.output
    assert "10000000" in result.output


# --- 5. the lock, and directories of another kind ----------------------------------------------
def _hold_lock(study: Path) -> subprocess.Popen:
    """Another process holding `study`'s lock, as a running study does."""
    code = textwrap.dedent(
        f"""
        import sys, time
        from studies.grid import study_lock
        with study_lock({str(study)!r}):
            print("held", flush=True)
            time.sleep(60)
        """
    )
    process = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    assert process.stdout.readline().strip() == "held"
    return process


def test_reading_verbs_refuse_a_running_study(run, tmp_path):
    study = tmp_path / "s"
    _runs_file(study)
    (study / "scenario.toml").write_text("")
    process = _hold_lock(study)
    try:
        for verb in ("tables", "profile", "security"):
            result = run("study", verb, "--study", study)
            assert result.exit_code == 1, result.output
            assert "is in use" in result.output and f"pid {process.pid}" in result.output
        assert sorted(path.name for path in study.iterdir()) == [
            "runs.csv",
            "scenario.toml",
            "study.lock",
        ]
    finally:
        process.kill()
        process.wait()
    assert run("study", "tables", "--study", study, "--reps", 100).exit_code == 0
    assert not (study / "study.lock").exists()


def test_study_and_training_directories_are_told_apart(tmp_path):
    from studies.grid import is_study_dir, is_training_run_dir

    study = prepare_study_dir(tmp_path / "study", Scenario(), {})
    training = tmp_path / "train"
    training.mkdir()
    (training / "config.json").write_text("{}")
    (training / "checkpoint.pt").write_bytes(b"")
    assert is_study_dir(study) and not is_training_run_dir(study)
    assert is_training_run_dir(training) and not is_study_dir(training)
    assert not is_study_dir(tmp_path / "missing") and not is_training_run_dir(tmp_path)


def test_a_study_refuses_to_write_into_a_training_run(run, tmp_path):
    training = tmp_path / "train"
    training.mkdir()
    (training / "config.json").write_text("{}")
    (training / "policy.pt").write_bytes(b"weights")
    before = sorted(training.iterdir())
    result = run("study", "compare", "--preset", "quick", "--methods", "local", "--out", training)
    assert result.exit_code == 2 and "--out" in result.output
    assert "training run" in result.output
    _runs_file(tmp_path / "s")
    result = run("study", "tables", "--study", tmp_path / "s", "--out", training)
    assert result.exit_code == 2 and "training run" in result.output
    assert sorted(training.iterdir()) == before


def test_a_study_made_from_python_refuses_a_training_run_too(tmp_path):
    from studies.grid import StudyConfigError, run_study

    training = tmp_path / "train"
    training.mkdir()
    (training / "config.json").write_text('{"episodes": 3}')
    (training / "checkpoint.pt").write_bytes(b"weights")
    before = {path.name: path.read_bytes() for path in training.iterdir()}
    with pytest.raises(StudyConfigError, match="is a training run's directory"):
        run_study(training, Scenario(), {}, CELLS, _planning([]), QUIET)
    assert {path.name: path.read_bytes() for path in training.iterdir()} == before


# --- 6. full disk ------------------------------------------------------------------------------
def _disk_full_on(monkeypatch, call: int):
    """DataFrame.to_csv raising ENOSPC (no file named, as the system says it) on call `call`."""
    original = pd.DataFrame.to_csv
    calls = []

    def to_csv(self, *args, **kwargs):
        calls.append(args[0] if args else None)
        if len(calls) == call:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(pd.DataFrame, "to_csv", to_csv)


def test_a_full_disk_names_the_file_and_keeps_the_old_tables(run, tmp_path, monkeypatch):
    study = tmp_path / "s"
    _runs_file(study)
    assert run("study", "tables", "--study", study, "--reps", 100).exit_code == 0
    before = {path.name: path.read_bytes() for path in study.iterdir()}
    _runs_file(study, _row("B", "noma", "paper", 0, 3.0))  # new runs: new tables
    before["runs.csv"] = (study / "runs.csv").read_bytes()
    _disk_full_on(monkeypatch, 2)
    result = run("study", "tables", "--study", study, "--reps", 100)
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert f"{study / 'normalised.csv'}: No space left on device" in result.output
    assert {path.name: path.read_bytes() for path in study.iterdir()} == before


def test_a_full_disk_in_a_new_directory_leaves_nothing(run, tmp_path, monkeypatch):
    _runs_file(tmp_path / "s")
    _disk_full_on(monkeypatch, 3)
    result = run("study", "tables", "--study", tmp_path / "s", "--out", tmp_path / "out")
    assert result.exit_code == 1 and f"{tmp_path / 'out' / 'paired.csv'}: No space" in result.output
    assert list((tmp_path / "out").iterdir()) == []


def test_a_full_disk_in_the_profile_keeps_the_table_and_the_figure(run, tmp_path, monkeypatch):
    study = tmp_path / "s"
    _runs_file(study)
    import studies.figures

    def no_space(figure, path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(studies.figures, "save_figure", no_space)
    result = run("study", "profile", "--study", study)
    assert result.exit_code == 1 and f"{study / 'profile.png'}: No space" in result.output
    assert sorted(path.name for path in study.iterdir()) == ["runs.csv"]


# --- 7. workers end with their study ------------------------------------------------------------
WORKER_STUDY = """
import os, sys, time
from pathlib import Path
from model.scenario import Scenario
from studies.grid import Cell, CellResult, Execution, prepare_study_dir, run_grid

def wait(cell, config, scenario_toml):
    Path(config["pids"], str(os.getpid())).write_text("")
    time.sleep(120)
    return CellResult({{}})

if __name__ == "__main__":
    study = prepare_study_dir({study!r}, Scenario(), {{}})
    cells = [Cell("m", "noma", "paper", seed) for seed in range(2)]
    run_grid(cells, wait, study, {{"pids": {pids!r}}}, Execution(workers=2, progress=False))
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    except OSError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True
    return state != "Z"  # a zombie has ended; only its exit status is left


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")
def test_workers_end_when_the_study_process_is_killed(tmp_path):
    pids = tmp_path / "pids"
    pids.mkdir()
    script = tmp_path / "study.py"
    script.write_text(WORKER_STUDY.format(study=str(tmp_path / "study"), pids=str(pids)))
    parent = subprocess.Popen([sys.executable, str(script)], cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = [int(path.name) for path in pids.iterdir()]
        assert len(workers) == 2
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 5
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in workers)
    finally:
        parent.kill()
        for pid in [int(path.name) for path in pids.iterdir()]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_a_full_disk_while_storing_a_cell_names_the_cell_file(tmp_path, monkeypatch):
    import studies.grid

    study = prepare_study_dir(tmp_path / "study", Scenario(), {})

    def no_space(path, text):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(studies.grid, "atomic_write_text", no_space)
    with pytest.raises(OSError) as error:
        _store(study, CELLS[0], CellResult({"value": 1}, {"plan.csv": PLAN}))
    assert error.value.filename == str(study / "cells" / f"{CELLS[0].key}.plan.csv")
    assert finished_cells(study) == []


def test_a_figure_and_its_table_are_written_together(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from studies.figures import held_figures, save_figure, write_with_figures

    (tmp_path / "old.png").write_bytes(b"old")
    with held_figures() as figures:
        save_figure(plt.figure(), tmp_path / "old.png")
    assert (tmp_path / "old.png").read_bytes() == b"old"  # held, not written yet
    _disk_full_on(monkeypatch, 1)
    with pytest.raises(OSError, match="No space") as error:
        write_with_figures({tmp_path / "table.csv": pd.DataFrame({"a": [1]})}, figures)
    assert error.value.filename == str(tmp_path / "table.csv")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["old.png"]
    assert (tmp_path / "old.png").read_bytes() == b"old"
    monkeypatch.undo()
    write_with_figures({tmp_path / "table.csv": pd.DataFrame({"a": [1]})}, figures)
    assert (tmp_path / "old.png").read_bytes()[:4] == b"\x89PNG"
