"""The method registry: one `MethodSpec` per method, and everything built from it."""

import json
import re

import pandas as pd
import pytest

from model.scenario import Scenario
from model.scenario_file import scenario_to_toml
from studies.compare import (
    COMPARE_GROUPS,
    PRESETS,
    compare_cells,
    compare_methods,
    run_compare,
)
from studies.grid import Cell, Execution
from studies.methods import (
    METHODS,
    NO_SCHEME,
    PRESET_NAMES,
    MethodRun,
    MethodSpec,
    method_names,
    method_spec,
    optional_methods_missing,
    register_method,
    run_cell,
    schemes_of,
    unregister_method,
)
from studies.presets import method_settings

TOY_SETTINGS = {"quick": {"effort": 1}, "default": {"effort": 2}, "paper": {}}
CALLS = []  # (scheme, seed, settings) of every call of the toy method


def local_copy(scenario, scheme, seed, settings):
    """A toy method: the all-local plan, whatever the scheme."""
    from solvers.baselines import local_plan

    CALLS.append((scheme, seed, dict(settings)))
    return MethodRun(local_plan(scenario), 0.0)


@pytest.fixture
def toy_method():
    """A toy method registered for one test; the registry is as it was afterwards."""
    before = dict(METHODS)
    CALLS.clear()
    spec = register_method(
        MethodSpec(name="toy", run=local_copy, settings=TOY_SETTINGS, seeded=False)
    )
    yield spec
    unregister_method("toy")
    assert dict(METHODS) == before and tuple(METHODS) == tuple(before)


def test_a_registered_method_runs_in_a_quick_compare(tmp_path, toy_method):
    out = tmp_path / "compare"
    runs, summary = run_compare(
        out,
        preset="quick",
        methods=["toy", "local"],
        execution=Execution(progress=False),
        echo=lambda *_: None,
    )
    written = pd.read_csv(out / "runs.csv")
    assert len(written) == len(runs) == 6  # the toy: 2 schemes x 2 layouts; local: 2 layouts
    assert set(summary["method"]) == {"toy", "local"}
    toy = written[written["method"] == "toy"].sort_values(["scheme", "layout"])
    # seedless, both schemes, the paper's layout and the quick preset's random one
    assert list(zip(toy["scheme"], toy["layout"], toy["seed"], strict=True)) == [
        ("noma", "paper", 0),
        ("noma", "random-0", 0),
        ("tdma", "paper", 0),
        ("tdma", "random-0", 0),
    ]
    assert toy["feasible"].all() and (toy["no_plan"].isna() | (toy["no_plan"] == "")).all()
    local = written[written["method"] == "local"].set_index("layout")["cost"]
    assert toy["cost"].tolist() == [local[layout] for layout in toy["layout"]]
    assert set(written["method"]) == {"toy", "local"}
    # ran in this process (workers=1), seedless, with the quick preset's settings
    assert sorted(scheme for scheme, _, _ in CALLS) == ["noma", "noma", "tdma", "tdma"]
    assert all(seed == 0 and settings == TOY_SETTINGS["quick"] for _, seed, settings in CALLS)
    config = json.loads((out / "config.json").read_text())
    assert config["methods"] == {"toy": TOY_SETTINGS["quick"], "local": {}}
    assert (out / "cells" / "toy_noma_paper_seed0.plan.csv").exists()


def test_registration_reaches_presets_compare_and_cli(toy_method):
    from uavmec.cli import main, parse_methods

    assert method_names()[-1] == "toy" and schemes_of("toy") == ("noma", "tdma")
    assert method_settings("default", ["toy"]) == {"toy": TOY_SETTINGS["default"]}
    assert "toy" in compare_methods()
    assert parse_methods("toy,local") == ("toy", "local")
    (option,) = [
        p for p in main.commands["study"].commands["compare"].params if p.name == "methods"
    ]
    assert option.help.endswith(", ppo, toy.")
    unregister_method("toy")
    try:
        with pytest.raises(ValueError, match="method\\(s\\) toy not known"):
            method_settings("quick", ["toy"])
        assert "toy" not in compare_methods()
        with pytest.raises(Exception, match="unknown method\\(s\\) toy"):
            parse_methods("toy")
    finally:
        register_method(toy_method)


def test_cli_presets_and_compare_are_the_registry():
    import click

    from uavmec.cli import main, parse_methods

    names = tuple(METHODS)
    # every study verb with --methods lists exactly the registry's names, in its order
    commands = main.commands["study"].commands
    with_methods = [c for c in commands.values() if any(p.name == "methods" for p in c.params)]
    assert {c.name for c in with_methods} >= {"compare", "scale", "weights", "trajectory"}
    for command in with_methods:
        (option,) = [p for p in command.params if p.name == "methods"]
        assert option.help.endswith(f"allowed: {', '.join(names)}.")
    with pytest.raises(click.BadParameter, match=re.escape(f"allowed: {', '.join(names)}") + "$"):
        parse_methods("sca,nope")
    # every preset holds exactly the registry's settings
    for preset in PRESET_NAMES:
        assert method_settings(preset, names) == {
            n: dict(METHODS[n].settings[preset]) for n in names
        }
    # compare's default methods and grid follow the specs
    main, scratch = compare_methods(), compare_methods("from-scratch")
    assert main == tuple(n for n, s in METHODS.items() if s.in_compare and not s.trains_in_cell)
    assert scratch == tuple(n for n, s in METHODS.items() if s.in_compare and s.trains_in_cell)
    assert "ppo" in scratch and "ddpg" in scratch and "sca" in main and "ddpg-shipped" in main
    with pytest.raises(ValueError, match="group = 'nope' is not known; allowed: main, from-"):
        compare_methods("nope")
    (group,) = [p for p in commands["compare"].params if p.name == "group"]
    assert tuple(group.type.choices) == COMPARE_GROUPS
    assert {c.method for c in compare_cells(PRESETS["quick"], group="from-scratch")} == set(scratch)
    preset = PRESETS["paper"]
    cells = compare_cells(preset)
    for name in compare_methods():
        spec = METHODS[name]
        mine = {(c.scheme, c.layout, c.seed) for c in cells if c.method == name}
        seeds = spec.fixed_seeds or (preset.seeds if spec.seeded else preset.seeds[:1])
        layouts = ["paper"] + [f"random-{i}" for i in range(preset.random_layouts)]
        layouts = layouts[:1] if spec.paper_layout_only else layouts
        assert mine == {
            (s, layout, seed) for s in spec.schemes for layout in layouts for seed in seeds
        }
    assert {c.method for c in cells} == set(compare_methods())


def test_the_built_in_specs():
    assert method_names() == (
        "local",
        "fly-and-serve",
        "shared-hover",
        "sca",
        "sca-starts",
        "ddpg",
        "ddpg-paper",
        "ddpg+sca",
        "ddpg-shipped",
        "ddpg-paper-shipped",
        "general",
        "general+sca",
        "td3",
        "sac",
        "ppo",
    )
    assert METHODS["local"].schemes == (NO_SCHEME,) and METHODS["local"].schemeless
    assert {n for n, s in METHODS.items() if not s.seeded} == {
        "local",
        "fly-and-serve",
        "shared-hover",
        "sca",
        "sca-starts",
        "general",
        "general+sca",
    }
    shipped = {"ddpg-shipped", "ddpg-paper-shipped"}
    assert {n for n, s in METHODS.items() if s.paper_layout_only} == shipped
    assert all(METHODS[n].fixed_seeds == (0, 1, 2) for n in shipped)
    # the shipped policies, zero-shot on every layout and polished, are in the main table
    assert {"general", "general+sca", "sca", "sca-starts", "shared-hover"} <= set(compare_methods())
    # SCA/BCD from several starts: the same rounds as SCA/BCD's at every preset
    for preset in ("quick", "default", "paper"):
        assert METHODS["sca-starts"].settings[preset] == {
            **METHODS["sca"].settings[preset], "starts": 3
        }  # fmt: skip
    assert "ddpg-paper" not in compare_methods("from-scratch")
    assert "ddpg+sca" in compare_methods("from-scratch")
    # the learners that train in the cell are the from-scratch group's, and only they
    assert {n for n, s in METHODS.items() if s.trains_in_cell} == {
        "ddpg", "ddpg-paper", "ddpg+sca", "td3", "sac", "ppo"
    }  # fmt: skip
    # DDPG, its unshielded twin and the polished DDPG train with the same budget.
    for preset in ("quick", "default", "paper"):
        budget = METHODS["ddpg"].settings[preset]
        assert METHODS["ddpg-paper"].settings[preset] == budget
        assert {
            k: v for k, v in METHODS["ddpg+sca"].settings[preset].items() if k != "max_iter"
        } == budget
    peers = {n for n, s in METHODS.items() if s.dependency == "stable_baselines3"}
    assert peers == {"td3", "sac", "ppo"}
    # the learners share the step budget: DDPG's episodes at 200 steps an episode
    for preset in ("default", "paper"):
        steps = {METHODS[n].settings[preset]["timesteps"] for n in peers}
        assert steps == {200 * METHODS["ddpg"].settings[preset]["episodes"]}
    assert {METHODS[n].settings["quick"]["timesteps"] for n in peers} == {200}


def test_ddpg_and_its_peers_take_ddpg_config_defaults():
    from drl import DDPGConfig
    from studies.methods import _off_policy_arguments, _on_policy_arguments

    ddpg = DDPGConfig()
    # the presets set DDPG's budget only; the rest is DDPGConfig's
    assert {key for preset in PRESET_NAMES for key in METHODS["ddpg"].settings[preset]} == {
        "episodes",
        "max_slots",
    }
    off = _off_policy_arguments(ddpg)
    assert (off["buffer_size"], off["batch_size"], off["gamma"], off["learning_starts"]) == (
        ddpg.buffer_size,
        ddpg.batch_size,
        ddpg.gamma,
        ddpg.learning_starts,
    )
    assert off["policy_kwargs"]["net_arch"] == list(ddpg.hidden_sizes)
    on = _on_policy_arguments(ddpg)
    assert "buffer_size" not in on and "learning_starts" not in on
    assert on["policy_kwargs"]["net_arch"] == {
        "pi": list(ddpg.hidden_sizes),
        "vf": list(ddpg.hidden_sizes),
    }
    assert on["gamma"] == ddpg.gamma == 0.99
    for preset in PRESET_NAMES:  # whole rollouts fill each preset's step budget
        settings = {"n_steps": on["n_steps"], **METHODS["ppo"].settings[preset]}
        assert settings["timesteps"] % settings["n_steps"] == 0


@pytest.mark.parametrize(
    ("method", "settings", "message"),
    [
        ("ppo", {"timesteps": 200, "buffer_size": 10}, "unknown setting\\(s\\) buffer_size"),
        ("td3", {"timesteps": 200, "n_steps": 10}, "unknown setting\\(s\\) n_steps"),
        ("ppo", {"timesteps": 150, "n_steps": 100}, "not a multiple of n_steps = 100"),
        ("sac", {}, "need timesteps"),
    ],
)
def test_a_peer_refuses_settings_of_the_other_kind(method, settings, message):
    assert optional_methods_missing([method]) == {}  # the dev extra has stable-baselines3
    with pytest.raises(ValueError, match=message):
        METHODS[method].run(Scenario(), "noma", 0, settings)


def run_nothing(scenario, scheme, seed, settings):
    raise AssertionError("not run")


@pytest.mark.parametrize(
    ("fields", "error", "message"),
    [
        ({"name": "Bad_Name"}, ValueError, "name must be lower-case"),
        ({"name": "a,b"}, ValueError, "name must be lower-case"),
        ({"run": "not a function"}, TypeError, "is not callable"),
        ({"settings": {"quick": {}, "default": {}}}, ValueError, "each preset quick, default"),
        ({"settings": {p: {"x": object()} for p in PRESET_NAMES}}, ValueError, "JSON values"),
        ({"schemes": ("qam",)}, ValueError, "schemes = \\('qam',\\)"),
        ({"schemes": ()}, ValueError, "schemes = \\(\\)"),
        ({"fixed_seeds": ()}, ValueError, "fixed_seeds"),
        ({"seeded": "yes"}, TypeError, "seeded = 'yes' must be a bool"),
        ({"extra": "peers"}, ValueError, "names no dependency"),
    ],
)
def test_a_bad_spec_is_refused(fields, error, message):
    with pytest.raises(error, match=message):
        MethodSpec(**{"name": "toy", "run": run_nothing, **fields})


def test_duplicates_and_unknown_names_are_refused(toy_method):
    with pytest.raises(ValueError, match="method 'toy' is registered already"):
        register_method(MethodSpec(name="toy", run=run_nothing))
    with pytest.raises(ValueError, match="method 'sca' is registered already"):
        register_method(MethodSpec(name="sca", run=run_nothing))
    with pytest.raises(TypeError, match="takes a MethodSpec"):
        register_method(local_copy)
    with pytest.raises(ValueError, match="method 'nope' is not known; allowed: local,"):
        unregister_method("nope")
    with pytest.raises(ValueError, match="method 'nope' is not known; allowed: local,"):
        method_spec("nope")
    # what a worker process that does not know a method says
    with pytest.raises(ValueError, match=r"not known in this process.*workers=1"):
        run_cell(Cell("nope", "noma"), {}, scenario_to_toml(Scenario()))


def test_a_missing_dependency_names_its_extra(toy_method):
    spec = MethodSpec(name="needs-extra", run=run_nothing, dependency="no_such_module_here")
    register_method(spec)
    try:
        assert optional_methods_missing(["needs-extra", "local", "unknown"]) == {
            "needs-extra": "no_such_module_here is not installed"
        }
    finally:
        unregister_method("needs-extra")


def test_the_peers_keep_their_cheapest_feasible_evaluated_plan():
    """The stable-baselines3 peers' model selection, as DDPG's best_policy.pt: every
    `every_episodes` training episodes the deterministic episode is judged, the cheapest kept."""
    import numpy as np

    from drl import UavMecEnv, action_size
    from model.evaluate import evaluate
    from studies.methods import _cheapest_plan_callback, _deterministic_episode

    scenario = Scenario()
    levels = [0.9, 0.2, 0.6, 0.4]  # one constant action per evaluated policy

    class ConstantPolicies:
        level = levels[0]

        def predict(self, observation, deterministic):
            return np.full(action_size(scenario.num_users), self.level, np.float32), None

    env = UavMecEnv(scenario, "noma", max_slots=40)
    callback = _cheapest_plan_callback(env, seed=0, every_episodes=2)
    callback.model = ConstantPolicies()
    costs = []
    for level in levels:
        callback.model.level = level
        for done in (False, True, False, True):  # two training episodes per evaluation
            callback.locals = {"dones": [done]}
            assert callback._on_step()
        plan = callback.best[1]
        costs.append(evaluate(scenario, plan, "noma").cost)
    # The kept plan's cost is the running minimum, and each kept plan is feasible.
    judged = []
    for level in levels:
        callback.model.level = level
        judged.append(_deterministic_episode(callback.model, env, 0)[1].cost)
    assert costs == list(np.minimum.accumulate(judged))
    assert len(set(judged)) == len(judged)  # the levels give distinct plans
