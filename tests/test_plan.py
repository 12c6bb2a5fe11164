import numpy as np
import pytest

from model.plan import Plan, PlanError, plan_columns


def make_plan(scenario, slots=6, seed=0):
    rng = np.random.default_rng(seed)
    positions = scenario.uav_start + np.cumsum(
        np.vstack([np.zeros(3), rng.uniform(-3, 3, size=(slots, 3)) / 7]), axis=0
    )
    return Plan(
        positions,
        rng.uniform(0, 0.1, size=(slots, scenario.num_users)) / 3,
        rng.uniform(0, 1e8, size=(slots, scenario.num_users)) / 7,
    )


def test_csv_round_trip_is_exact(tmp_path, scenario):
    plan = make_plan(scenario)
    path = tmp_path / "plan.csv"
    plan.to_csv(path)
    back = Plan.from_csv(path, scenario)
    assert np.array_equal(back.positions_m, plan.positions_m)
    assert np.array_equal(back.tx_power_w, plan.tx_power_w)
    assert np.array_equal(back.cpu_hz, plan.cpu_hz)
    assert np.array_equal(back.uav_serving, plan.uav_serving)
    header = path.read_text().splitlines()[0].split(",")
    assert header == plan_columns(5)


def _write(tmp_path, text):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    return path


def _plan_text(tmp_path, scenario, edit):
    plan = make_plan(scenario, slots=3)
    path = tmp_path / "good.csv"
    plan.to_csv(path)
    table = path.read_text().splitlines()
    return _write(tmp_path, "\n".join(edit(table)) + "\n")


def _cell(table, row, column, value):
    header = table[0].split(",")
    cells = table[row + 1].split(",")
    cells[header.index(column)] = value
    table[row + 1] = ",".join(cells)
    return table


def _drop_column(table, column):
    index = table[0].split(",").index(column)
    return [",".join(c for i, c in enumerate(line.split(",")) if i != index) for line in table]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: _drop_column(t, "z_m"), "missing column(s) z_m"),
        (
            lambda t: _drop_column(_drop_column(t, "power_5_w"), "cpu_5_hz"),
            "plan has 4 users but the scenario has K = 5",
        ),
        (lambda t: _drop_column(t, "cpu_5_hz"), "missing column(s) cpu_5_hz"),
        (lambda t: _cell(t, 1, "power_3_w", ""), "column power_3_w at slot row 1 is empty"),
        (lambda t: _cell(t, 1, "power_3_w", "nan"), "column power_3_w at slot row 1 holds 'nan'"),
        (lambda t: _cell(t, 2, "cpu_1_hz", "fast"), "column cpu_1_hz at slot row 2 holds 'fast'"),
        (
            lambda t: _cell(t, 0, "x_m", "1.0"),
            "plan starts at [1.0, 250.0, 100.0] m but the "
            "scenario's q_S(0) is [0.0, 250.0, 100.0] m",
        ),
        (lambda t: _cell(t, 3, "power_1_w", "0.1"), "the last row (slot 3) holds only the final"),
        (lambda t: _cell(t, 1, "slot", "7"), "column slot must count 0, 1, ..., 3"),
        (lambda t: _cell(t, 1, "uav_serving", "2"), "column uav_serving at slot row 1 is 2.0"),
        (
            lambda t: _cell(_cell(t, 0, "uav_serving", "0"), 1, "uav_serving", "1"),
            "once the UAV has left it does not come back",
        ),
        (lambda t: [t[0] + ",extra"] + [line + ",1" for line in t[1:]], "unknown column(s) extra"),
        (lambda t: t[:2], "at least 2 rows"),
    ],
)
def test_malformed_plan_files_are_rejected(tmp_path, scenario, edit, message):
    path = _plan_text(tmp_path, scenario, edit)
    with pytest.raises(PlanError) as error:
        Plan.from_csv(path, scenario)
    assert message in str(error.value)


def test_plan_arrays_are_checked(scenario):
    with pytest.raises(PlanError, match="non-finite"):
        Plan(np.tile(scenario.uav_start, (3, 1)), np.full((2, 5), np.nan), np.zeros((2, 5)))
    with pytest.raises(PlanError, match="one fewer than the 3 positions"):
        Plan(np.tile(scenario.uav_start, (3, 1)), np.zeros((3, 5)), np.zeros((3, 5)))


def test_unreadable_file(tmp_path):
    with pytest.raises(PlanError, match="cannot read plan file"):
        Plan.from_csv(tmp_path / "missing.csv")
