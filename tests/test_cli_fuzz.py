"""A fuzz test of the command line (issue 12): hostile-but-fair scenario files, plan files and
output paths. Whatever the input, a command exits 0, 1 or 2 with a message, never a Python
traceback; it changes no input file; and it leaves no partial output behind."""

import os

from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from model.scenario import Scenario
from model.scenario_file import scenario_to_toml
from solvers.baselines import fly_and_serve_plan
from uavmec.cli import main

SCENARIO_TOML = scenario_to_toml(Scenario())
PLAN_CSV = None  # built once, lazily (a plan of the paper's scenario)


def plan_csv() -> str:
    global PLAN_CSV
    if PLAN_CSV is None:
        PLAN_CSV = fly_and_serve_plan(Scenario(), "noma").to_frame().to_csv(index=False)
    return PLAN_CSV


def _replace_value(text: str, key: str, value: str) -> str:
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.split("=")[0].strip() == key:
            lines[i] = f"{key} = {value}"
    return "\n".join(lines) + "\n"


SCENARIO_KEYS = ["slot_s", "task_bits", "num_users", "max_tx_power_w", "eve_radius_m"]
VALUES = ["0", "-1", "1e308", "nan", "inf", '"x"', "1e-300", "1000", "[1, 2]"]


@st.composite
def scenario_bytes(draw) -> bytes:
    kind = draw(st.sampled_from(["valid", "value", "truncated", "garbage", "bom"]))
    text = SCENARIO_TOML
    if kind == "value":
        text = _replace_value(
            text, draw(st.sampled_from(SCENARIO_KEYS)), draw(st.sampled_from(VALUES))
        )
    elif kind == "truncated":
        text = text[: draw(st.integers(0, len(text)))]
    elif kind == "garbage":
        return draw(st.binary(max_size=64))
    elif kind == "bom":
        return b"\xef\xbb\xbf" + text.encode()
    return text.encode()


@st.composite
def plan_bytes(draw) -> bytes:
    text = plan_csv()
    lines = text.splitlines()
    kind = draw(st.sampled_from(["valid", "cut", "value", "drop", "garbage", "non-utf8"]))
    if kind == "cut":
        lines[-1] = lines[-1][: draw(st.integers(0, len(lines[-1])))]
    elif kind == "value":
        row = draw(st.integers(1, len(lines) - 1))
        cells = lines[row].split(",")
        cells[draw(st.integers(0, len(cells) - 1))] = draw(
            st.sampled_from(["nan", "inf", "1e308", "-1e308", "", "x", "1e-320"])
        )
        lines[row] = ",".join(cells)
    elif kind == "drop":
        del lines[draw(st.integers(0, len(lines) - 1))]
    elif kind == "garbage":
        return draw(st.binary(max_size=64))
    elif kind == "non-utf8":
        return ("\n".join(lines) + "\n").encode() + b"\xff\xfe"
    return ("\n".join(lines) + "\n").encode()


OUTPUTS = ["new", "plan", "scenario", "directory", "under-file", "empty"]


def _output(kind: str, root) -> str:
    return {
        "new": str(root / "out" / "result.csv"),
        "plan": str(root / "plan.csv"),
        "scenario": str(root / "scenario.toml"),
        "directory": str(root),
        "under-file": str(root / "plan.csv" / "x.csv"),
        "empty": "",
    }[kind]


@settings(
    max_examples=60,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    scenario=scenario_bytes(),
    plan=plan_bytes(),
    output=st.sampled_from(OUTPUTS),
    command=st.sampled_from(["evaluate", "evaluate-json", "baseline", "show"]),
)
def test_the_cli_answers_every_input_with_an_exit_code_not_a_traceback(
    tmp_path_factory, tree_bytes, scenario, plan, output, command
):
    root = tmp_path_factory.mktemp("fuzz")
    (root / "scenario.toml").write_bytes(scenario)
    (root / "plan.csv").write_bytes(plan)
    before = tree_bytes(root)
    out = _output(output, root)
    arguments = {
        "evaluate": [
            "evaluate",
            str(root / "plan.csv"),
            "--scenario",
            str(root / "scenario.toml"),
            "--per-slot",
            out,
        ],
        "evaluate-json": [
            "evaluate",
            str(root / "plan.csv"),
            "--scenario",
            str(root / "scenario.toml"),
            "--json",
        ],
        "baseline": ["baseline", "local", "--scenario", str(root / "scenario.toml"), "-o", out],
        "show": ["scenario", "show", "--scenario", str(root / "scenario.toml"), "--json"],
    }[command]
    result = CliRunner().invoke(main, arguments)
    assert result.exit_code in (0, 1, 2), (arguments, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        arguments,
        repr(result.exception),
    )
    assert "Traceback" not in result.output
    after = tree_bytes(root)
    # Every file but the command's own output is as it was (the inputs above all), and nothing
    # is left but what was there and, on success, that output.
    written = os.path.relpath(out, root) if command in ("evaluate", "baseline") and out else None
    for name, content in before.items():
        if name != written:
            assert after.get(name) == content, (name, arguments, result.output)
    extra = set(after) - set(before)
    if result.exit_code == 0 and written is not None:
        assert extra <= {written}, (extra, arguments)
        assert written in after, (arguments, result.output)
    else:
        assert extra == set(), (extra, arguments, result.output)
    if command in ("evaluate-json", "show") and result.exit_code == 0:
        import json

        json.loads(
            result.output, parse_constant=lambda name: (_ for _ in ()).throw(ValueError(name))
        )
