"""The `uavmec` command: a thin layer over the library; each action is also a Python call."""

from __future__ import annotations

import contextlib
import json
import os
import sys
from pathlib import Path

import click

from model.atomic import OutputError, atomic_path, atomic_paths, check_outputs
from model.evaluate import Evaluation, evaluate
from model.plan import Plan, PlanError
from model.scenario import Scenario, ScenarioError, with_random_users
from model.scenario_file import load_scenario, save_scenario, scenario_to_toml
from model.transition import SCHEMES
from studies.grid import BACKENDS
from studies.methods import PRESET_NAMES, method_names


class OutputPath(click.Path):
    """``click.Path`` for something a command writes: an empty path is refused (click would
    take it for the current directory), and so is a file's path ending in ``/`` (a pathlib
    Path drops the slash, so ``-o newdir/sub/`` would write a file named ``sub``)."""

    def convert(self, value, param, ctx):
        if isinstance(value, str) and value == "":
            self.fail("the path is empty", param, ctx)
        if isinstance(value, str) and not self.dir_okay and value.endswith(("/", os.sep)):
            self.fail(
                f"{value!r} ends in '/', which names a directory; this option writes a file: "
                "give its file name",
                param,
                ctx,
            )
        return super().convert(value, param, ctx)


SCENARIO_OPTION = click.option(
    "--scenario",
    "scenario_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Scenario TOML file (default: the paper's scenario).",
)
PLAN_OUTPUT_OPTION = click.option(
    "-o",
    "--output",
    type=OutputPath(dir_okay=False, path_type=Path),
    required=True,
    help="Plan CSV to write.",
)
SCHEME_OPTION = click.option(
    "--scheme",
    type=click.Choice(SCHEMES),
    default="noma",
    show_default=True,
    help="Multiple access at the UAV: NOMA, or the TDMA benchmark.",
)
NUM_ENVS_OPTION = click.option(
    "--num-envs",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Environments stepped side by side, one update per step of all (needs the safety "
    "layer; 1 is the paper's loop).",
)


@contextlib.contextmanager
def training_messages():
    """A training command's refusals and failures (a run in use, a file that exists or is
    missing, a bad setting, a diverged run, a write error) as messages, exit 1: never a
    traceback."""
    from drl import TrainingDivergedError
    from drl.runs import RunInUseError

    try:
        yield
    except (
        ValueError,
        TrainingDivergedError,
        RunInUseError,
        FileExistsError,
        FileNotFoundError,
    ) as error:
        raise click.ClickException(str(error)) from None
    except OSError as error:
        raise click.ClickException(os_message(error)) from None


FORCE_OPTION = click.option(
    "--force",
    is_flag=True,
    help="Start the run in --out over, replacing the run it holds (checkpoint, policies, logs).",
)


def check_run_out(out: Path, resume: bool, force: bool) -> None:
    """A training command's --out, before any work: never a study directory, and a directory
    holding a run only with --resume (continue it) or --force (start it over)."""
    from drl.runs import existing_run_files, is_study_dir

    if resume and force:
        raise click.UsageError("--resume and --force exclude each other: continue the run, or "
                               "start it over")  # fmt: skip
    if is_study_dir(out):  # even with --force: a study is no run to start over
        raise click.BadParameter(
            f"{out} is a study directory (`uavmec study`'s --out); training there would "
            "replace its config.json and scenario.toml: choose another --out for the run",
            param_hint="'--out'",
        )
    found = existing_run_files(out)
    if found and not (resume or force):
        raise click.BadParameter(
            f"{out} holds a run ({', '.join(found)}); continue it with --resume, start it over "
            "with --force, or choose another --out",
            param_hint="'--out'",
        )


def read_scenario(scenario_file: Path | None) -> Scenario:
    """The scenario of a --scenario option, errors turned into a clean CLI message."""
    if scenario_file is None:
        return Scenario()
    try:
        return load_scenario(scenario_file)
    except ScenarioError as error:
        raise click.ClickException(str(error)) from None


def read_plan(plan_file: Path, scenario: Scenario) -> Plan:
    """The plan of a PLAN.csv argument or option for `scenario`, errors turned into a clean CLI
    message (the file's name and what is wrong)."""
    try:
        return Plan.from_csv(plan_file, scenario)
    except PlanError as error:
        raise click.ClickException(str(error)) from None


def check_paths(outputs=(), inputs=(), directories=()) -> None:
    """Every command that writes calls this first, before any work: `check_outputs` (no output
    is an input or another output; each can be written), a refusal a usage error naming the
    option and the path."""
    try:
        check_outputs(outputs, inputs, directories)
    except OutputError as error:
        raise click.BadParameter(str(error), param_hint=f"'{error.option}'") from None


def os_message(error: OSError, path=None) -> str:
    """An OSError in one line: the file it concerns and why (the project's own message as is)."""
    if error.strerror is None:
        return str(error)
    return f"{path if path is not None else error.filename}: {error.strerror}"


@contextlib.contextmanager
def writing(path):
    """Turn an OSError while writing `path` (disk full, a device's error) into a message."""
    try:
        yield
    except OSError as error:
        if error.strerror is None:  # the project's own message (a file that exists, say)
            raise click.ClickException(str(error)) from None
        # atomic_path names the file it was writing (one of several, with atomic_paths).
        raise click.ClickException(
            f"cannot write {error.filename or path}: {error.strerror}"
        ) from None


@click.group()
@click.version_option(package_name="uavmec")
def main() -> None:
    """uavmec: secure computation offloading to a UAV edge server (NOMA, jammer, eavesdropper)."""


# --- scenario ---------------------------------------------------------------------------------
@main.group()
def scenario() -> None:
    """Write or show scenario files."""


@scenario.command("new")
@click.argument("file", type=OutputPath(dir_okay=False, path_type=Path))
@click.option(
    "--layout-seed",
    type=click.IntRange(min=0),
    default=None,
    help="Draw the users uniformly over the area (outside the disk) with this seed.",
)
@click.option(
    "--users",
    "num_users",
    type=click.IntRange(min=1),
    default=None,
    help="Number of users K of the random layout (with --layout-seed).",
)
@click.option("--force", is_flag=True, help="Replace FILE if it exists.")
def scenario_new(file: Path, layout_seed: int | None, num_users: int | None, force: bool) -> None:
    """Write the default scenario to FILE, one comment per field."""
    check_paths([("FILE", file)])
    chosen = Scenario()
    if layout_seed is not None:
        try:
            chosen = with_random_users(chosen, layout_seed, num_users)
        except ScenarioError as error:
            raise click.BadParameter(str(error), param_hint="'--users'") from None
    elif num_users is not None:
        raise click.UsageError("--users needs --layout-seed (a random layout of K users)")
    try:
        with writing(file):
            save_scenario(chosen, file, overwrite=force)
    except FileExistsError as error:
        raise click.ClickException(str(error)) from None
    click.echo(f"wrote {file}")


@scenario.command("show")
@SCENARIO_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print the fields in SI units as JSON.")
def scenario_show(scenario_file: Path | None, as_json: bool) -> None:
    """Print the resolved scenario (defaults filled in)."""
    resolved = read_scenario(scenario_file)
    if as_json:
        click.echo(json.dumps(resolved.to_dict(), indent=2, allow_nan=False))
    else:
        click.echo(scenario_to_toml(resolved), nl=False)


# --- evaluate ---------------------------------------------------------------------------------
@main.command("evaluate")
@click.argument(
    "plan_file", metavar="PLAN.csv", type=click.Path(exists=True, dir_okay=False, path_type=Path)
)
@SCENARIO_OPTION
@SCHEME_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print the evaluation as JSON.")
@click.option(
    "--per-slot",
    "per_slot",
    type=OutputPath(dir_okay=False, path_type=Path),
    default=None,
    help="Also write one row per slot (rates, data, energy, flags).",
)
def evaluate_command(
    plan_file: Path, scenario_file: Path | None, scheme: str, as_json: bool, per_slot: Path | None
) -> None:
    """Judge a plan: cost, energy, delay, unfinished data and every constraint."""
    check_paths(
        [("--per-slot", per_slot)], [("PLAN.csv", plan_file), ("--scenario", scenario_file)]
    )
    resolved = read_scenario(scenario_file)
    plan = read_plan(plan_file, resolved)
    try:
        result = evaluate(resolved, plan, scheme)
    except PlanError as error:
        raise click.ClickException(f"{plan_file}: {error}") from None
    if per_slot is not None:
        with writing(per_slot), atomic_path(per_slot) as temporary:
            result.per_slot().to_csv(temporary, index=False)
    if as_json:
        click.echo(json.dumps(result.to_dict(), indent=2, allow_nan=False))
    else:
        click.echo(format_evaluation(result, resolved, str(plan_file)))


def format_evaluation(result: Evaluation, scenario: Scenario, name: str) -> str:
    """A readable summary of an evaluation."""
    per_user = ", ".join(f"{d:g}" for d in result.user_delay_s)
    lines = [
        f"plan {name}: {result.num_slots} slots ({result.num_slots * scenario.slot_s:g} s), "
        f"scheme {result.scheme}",
        f"  cost U_c           {result.cost:.6g}",
        f"  users' energy E_c  {result.energy_j:.6g} J",
        f"  users' delay T_c   {result.delay_s:g} s (per user: {per_user} s)",
        f"  unfinished data    {result.unfinished_bits:.6g} bit",
        f"  UAV energy         {result.uav_energy_j:.6g} J of {scenario.uav_energy_budget_j:g} J "
        f"(flight {result.uav_flight_energy_j:.6g} J, computing "
        f"{result.uav_computing_energy_j:.6g} J)",
    ]
    broken = {k: r for k, r in result.violations.items() if r.slots}
    if broken:
        lines.append("  constraints broken:")
        for kind, report in broken.items():
            lines.append(
                f"    {kind:<11} {report.slots} slot(s), worst {report.worst:.4g} {report.unit}"
            )
    else:
        lines.append("  constraints        all met in every slot")
    lines.append(f"  feasible           {'yes' if result.feasible else 'NO'}")
    return "\n".join(lines)


# --- baselines --------------------------------------------------------------------------------
@main.group()
def baseline() -> None:
    """Simple plan generators."""


def _write_plan(plan: Plan, output: Path) -> None:
    """Write a plan to -o (checked up front with `check_paths`); a write error is a message."""
    with writing(output):
        plan.to_csv(output)
    click.echo(f"wrote {output} ({plan.num_slots} slots)")


def _baseline_plan(generate) -> Plan:
    """The plan `generate()` builds. A generator that finds no feasible plan
    (`NoFeasiblePlanError`, naming what breaks) or whose plan the model cannot judge
    (`PlanError`) is a message and exit 1, before anything is written."""
    from solvers.baselines import NoFeasiblePlanError

    try:
        return generate()
    except (NoFeasiblePlanError, PlanError) as error:
        raise click.ClickException(str(error)) from None


@baseline.command("local")
@SCENARIO_OPTION
@PLAN_OUTPUT_OPTION
def baseline_local(scenario_file: Path | None, output: Path) -> None:
    """All-local computing: every user at F_max, nothing offloaded, the UAV unused."""
    check_paths([("-o", output)], [("--scenario", scenario_file)])
    from solvers.baselines import local_plan

    scenario = read_scenario(scenario_file)
    _write_plan(_baseline_plan(lambda: local_plan(scenario)), output)


def _heuristic_command(name: str, function_name: str, summary: str) -> None:
    @baseline.command(name, help=summary)
    @SCENARIO_OPTION
    @SCHEME_OPTION
    @PLAN_OUTPUT_OPTION
    def command(scenario_file: Path | None, scheme: str, output: Path) -> None:
        check_paths([("-o", output)], [("--scenario", scenario_file)])
        import solvers.baselines

        generate = getattr(solvers.baselines, function_name)
        scenario = read_scenario(scenario_file)
        _write_plan(_baseline_plan(lambda: generate(scenario, scheme)), output)


_heuristic_command(
    "fly-and-serve",
    "fly_and_serve_plan",
    "Greedy heuristic: visit the users, let every secure user transmit at full power.",
)
_heuristic_command(
    "shared-hover",
    "shared_hover_plan",
    "Hover where the users left finish soonest together; suits TDMA.",
)


# --- studies ----------------------------------------------------------------------------------
@main.group()
def study() -> None:
    """Run every method on the same scenarios; tables as CSV, the paper's figures."""


def _cores() -> int:
    """The CPU cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def study_options(default_out: str):
    """The options every study verb shares."""

    def decorate(command):
        options = [
            SCENARIO_OPTION,
            click.option(
                "--preset",
                type=click.Choice(PRESET_NAMES),
                default="default",
                show_default=True,
                help="Size of the study.",
            ),
            click.option(
                "--out",
                "out_dir",
                type=OutputPath(file_okay=False, path_type=Path),
                default=Path(default_out),
                show_default=True,
                help="Study directory (rerun to resume).",
            ),
            click.option(
                "--workers",
                type=click.IntRange(min=1),
                default=_cores(),
                show_default="the cores available",
                help="Cells run in parallel, one thread each.",
            ),
            click.option(
                "--backend",
                type=click.Choice(BACKENDS),
                default="local",
                show_default=True,
                help="Worker processes here, or a Ray cluster.",
            ),
            click.option(
                "--address", default=None, help="Ray cluster address (default: start a local one)."
            ),
        ]
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


def _refuse_training_run(option: str, path) -> None:
    """A study never writes into a training run's directory (its checkpoint and config.json
    would sit beside cells of another kind, and `train --resume` would misread them)."""
    from studies.grid import is_training_run_dir

    if path is not None and is_training_run_dir(path):
        raise click.BadParameter(
            f"{path} is a training run's directory (it holds its checkpoint and config.json); "
            "choose another directory for the study",
            param_hint=f"'{option}'",
        )


def _execution(workers: int, backend: str, address: str | None):
    """The `studies.grid.Execution` of the shared options ``--workers``, ``--backend`` and
    ``--address``: the one place a study command builds it."""
    from studies.grid import Execution

    return Execution(workers=workers, backend=backend, address=address)


def _run_study(function, **kwargs) -> None:
    from studies.grid import StudyConfigError

    check_paths(directories=[("--out", kwargs.get("out_dir"))])
    _refuse_training_run("--out", kwargs.get("out_dir"))
    try:
        function(**kwargs, echo=click.echo)
    except (StudyConfigError, ScenarioError, ValueError, RuntimeError) as error:
        raise click.ClickException(str(error)) from None
    except OSError as error:
        raise click.ClickException(os_message(error)) from None


class _MethodsOption(click.Option):
    """``--methods``: its help lists the methods registered when it is shown."""

    @property
    def help(self) -> str:
        return (
            "Comma-separated methods to run instead of the study's own; allowed: "
            f"{', '.join(method_names())}."
        )

    @help.setter
    def help(self, text) -> None:  # click sets it on creation; the registry decides
        pass


METHODS_OPTION = click.option(
    "--methods",
    cls=_MethodsOption,
    default=None,
    metavar="M1,M2",
    callback=lambda context, parameter, text: parse_methods(text),
)


def parse_methods(text: str | None) -> tuple[str, ...] | None:
    """The methods of a --methods option, checked against the registry (`studies.methods`)."""
    if text is None:
        return None
    methods = tuple(dict.fromkeys(m.strip() for m in text.split(",") if m.strip()))
    if not methods:
        raise click.BadParameter(f"{text!r} names no method", param_hint="'--methods'")
    allowed = method_names()
    unknown = [m for m in methods if m not in allowed]
    if unknown:
        raise click.BadParameter(
            f"unknown method(s) {', '.join(unknown)}; allowed: {', '.join(allowed)}",
            param_hint="'--methods'",
        )
    return methods


@study.command("compare")
@study_options("results/compare")
@METHODS_OPTION
@click.option(
    "--group",
    type=click.Choice(["main", "from-scratch"]),
    default="main",
    show_default=True,
    help="The default methods: those that plan a layout without training on it (main), or "
    "the learners that train in each cell at the preset's budget (from-scratch).",
)
def study_compare(scenario_file, preset, out_dir, workers, backend, address, methods, group):
    """Every method and scheme on the paper's and seeded random layouts: runs.csv, summary.csv."""
    from studies.compare import run_compare

    _run_study(
        run_compare,
        out_dir=out_dir,
        scenario=read_scenario(scenario_file),
        preset=preset,
        methods=methods,
        group=group,
        execution=_execution(workers, backend, address),
    )


def _figure_command(name: str, summary: str):
    @study.command(name, help=summary)
    @study_options(f"results/{name}")
    @METHODS_OPTION
    def command(scenario_file, preset, out_dir, workers, backend, address, methods) -> None:
        from studies.figures import run_figure

        _run_study(
            run_figure,
            name=name,
            out_dir=out_dir,
            scenario=read_scenario(scenario_file),
            preset=preset,
            methods=methods,
            execution=_execution(workers, backend, address),
        )

    return command


for _name, _summary in (
    ("convergence", "DDPG's return and cost per episode for w1 in {0.2, 0.5, 0.8} (Fig 3)."),
    ("weights", "Energy and delay cost per w1 for Local, TDMA and NOMA (Fig 4)."),
    ("trajectory", "The UAV's 3-D and 2-D trajectories of the DDPG and SCA/BCD plans (Fig 5)."),
    ("data-size", "Cost against the task size L_k (Fig 6)."),
    ("secrecy", "Cost against R_min^sec, one line per radius r_E (Fig 7)."),
):
    _figure_command(_name, _summary)


def _own_methods_study(name: str, module: str, function: str, summary: str):
    """A study verb whose methods default to its own (`--methods` replaces them): `function`
    of `module`, called with the shared study options."""

    @study.command(name, help=summary)
    @study_options(f"results/{name}")
    @METHODS_OPTION
    def command(scenario_file, preset, out_dir, workers, backend, address, methods) -> None:
        import importlib

        run = getattr(importlib.import_module(module), function)
        kwargs = {} if methods is None else {"methods": methods}
        _run_study(
            run,
            out_dir=out_dir,
            scenario=read_scenario(scenario_file),
            preset=preset,
            execution=_execution(workers, backend, address),
            **kwargs,
        )

    return command


_own_methods_study(
    "scale",
    "studies.scale",
    "run_scale",
    "Cost and runtime of SCA/BCD and DDPG against K and the UAV's energy budget.",
)
_own_methods_study(
    "generalise",
    "studies.generalise",
    "run_generalise",
    "The shipped general policy on held-out layouts against SCA/BCD and shared-hover.",
)


def _finished_study_option(what: str):
    """--study: a finished study's directory, read and never rerun."""
    return click.option(
        "--study",
        "study_dir",
        type=click.Path(file_okay=False, path_type=Path),
        default=Path("results/compare"),
        show_default=True,
        help=f"A finished study whose {what}.",
    )


def _study_out_option(what: str):
    """--out: where a finished study's derived files go (the study's directory by default)."""
    return click.option(
        "--out",
        "out_dir",
        type=OutputPath(file_okay=False, path_type=Path),
        default=None,
        help=f"Where {what} (default: the study's directory).",
    )


@study.command("security")
@_finished_study_option("plans to check")
@click.option(
    "--samples",
    type=click.IntRange(min=1),
    default=2000,
    show_default=True,
    help="Uniform samples of the eavesdropper's disk (plus its rim and worst points).",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of the samples.",
)
@_study_out_option("security.csv goes")
def study_security(study_dir, samples, seed, out_dir) -> None:
    """Fraction of transmissions below R_min at actual eavesdropper positions, per plan."""
    from studies.security import MAX_SAMPLES, run_security

    if samples > MAX_SAMPLES:
        raise click.BadParameter(
            f"{samples} is more than {MAX_SAMPLES}, the most a check takes (each sample is "
            "checked against every transmission of every plan: more would run for days)",
            param_hint="'--samples'",
        )
    _refuse_training_run("--out", study_dir if out_dir is None else out_dir)
    _run_study(run_security, study_dir=study_dir, out_dir=out_dir, samples=samples, seed=seed)


@study.command("tables")
@_finished_study_option("runs.csv to read (nothing is rerun)")
@_study_out_option("summary.csv, normalised.csv and paired.csv go")
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of the bootstrap resamples.",
)
@click.option(
    "--reps",
    type=click.IntRange(min=100),
    default=10_000,
    show_default=True,
    help="Bootstrap resamples per interval.",
)
@click.option(
    "--resample",
    type=click.Choice(["layouts", "runs"]),
    default="layouts",
    show_default=True,
    help="Draw layouts, then runs within each (rliable's task bootstrap), or runs within each "
    "layout only (rliable's stratified bootstrap).",
)
def study_tables(study_dir, out_dir, seed, reps, resample) -> None:
    """Per-layout comparisons of a finished study: normalised costs, paired differences, wins
    and the probability of improvement, with bootstrap intervals."""
    from studies.paired import BootstrapSettings, run_tables

    check_paths(directories=[("--out", study_dir if out_dir is None else out_dir)])
    _refuse_training_run("--out", study_dir if out_dir is None else out_dir)
    settings = BootstrapSettings(reps=reps, seed=seed, resample=resample)
    _run_study(run_tables, study_dir=study_dir, out_dir=out_dir, settings=settings)


@study.command("profile")
@_finished_study_option("runs.csv to read (nothing is rerun)")
@_study_out_option("profile.csv and profile.png go")
@click.option(
    "--tau-max",
    type=click.FloatRange(min=1.0, min_open=True),
    default=None,
    help="Largest tau drawn (default: the largest finite ratio to the best).",
)
def study_profile(study_dir, out_dir, tau_max) -> None:
    """Performance profile of a finished study, per scheme: the fraction of each method's runs
    whose cost is within tau times the best feasible cost on their layout."""
    from studies.paired import run_profile

    check_paths(directories=[("--out", study_dir if out_dir is None else out_dir)])
    _refuse_training_run("--out", study_dir if out_dir is None else out_dir)
    _run_study(run_profile, study_dir=study_dir, out_dir=out_dir, tau_max=tau_max)


# --- the DDPG agent ---------------------------------------------------------------------------
@main.group()
def dataset() -> None:
    """Expert data for the general policy: SCA/BCD's plans on seeded training layouts."""


@dataset.command("build")
@SCENARIO_OPTION
@SCHEME_OPTION
@click.option(
    "--layouts",
    type=click.IntRange(min=1),
    required=True,
    help="Training layouts to solve (the first training layout seeds; more extends --out).",
)
@click.option(
    "--out",
    "out_dir",
    type=OutputPath(file_okay=False, path_type=Path),
    required=True,
    help="Dataset directory (rerun to resume).",
)
@click.option(
    "--max-iter",
    type=click.IntRange(min=1),
    default=20,
    show_default=True,
    help="SCA/BCD rounds per layout.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=_cores(),
    show_default="the cores available",
    help="Layouts solved in parallel, one thread each.",
)
@click.option(
    "--backend",
    type=click.Choice(BACKENDS),
    default="local",
    show_default=True,
    help="Worker processes here, or a Ray cluster.",
)
@click.option("--address", default=None, help="Ray cluster address (default: start a local one).")
def dataset_build(scenario_file, scheme, layouts, out_dir, max_iter, workers, backend, address):
    """Solve training layouts with SCA/BCD and store each plan as observations and actions."""
    from studies.dataset import build_dataset

    command = " ".join(["uavmec", "dataset", "build", *sys.argv[3:]]) if sys.argv else None
    _run_study(
        build_dataset,
        out_dir=out_dir,
        layouts=layouts,
        scheme=scheme,
        scenario=read_scenario(scenario_file),
        max_iter=max_iter,
        execution=_execution(workers, backend, address),
        command=command,
    )


@main.group()
def general() -> None:
    """The general policy: one actor for any layout of K users, cloned from SCA/BCD."""


@general.command("train")
@click.option(
    "--dataset",
    "dataset_dir",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    required=True,
    help="A dataset directory of `uavmec dataset build` (its scheme is the policy's).",
)
@click.option(
    "--out",
    "out_dir",
    type=OutputPath(file_okay=False, path_type=Path),
    required=True,
    help="Run directory: policy.pt, best_policy.pt, checkpoint.pt, log.csv.",
)
@click.option("--epochs", type=click.IntRange(min=1), default=None,
              help="Cloning epochs (default: CloneConfig's).")  # fmt: skip
@click.option(
    "--validation-layouts",
    type=click.IntRange(min=0),
    default=None,
    help="The dataset's last layouts kept out of the fit and flown at each checkpoint "
    "(default: CloneConfig's).",
)
@click.option("--lr", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Adam's peak learning rate (default: CloneConfig's).")  # fmt: skip
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--resume", is_flag=True, help="Continue the run in --out from its checkpoint.")
@FORCE_OPTION
@click.option(
    "--threads",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Torch CPU threads (the log is reproducible per thread count).",
)
def general_train(dataset_dir, out_dir, epochs, validation_layouts, lr, seed, resume, force,
                  threads):  # fmt: skip
    """Clone SCA/BCD's actions into one policy for any layout; print its validation flights."""
    import dataclasses

    import torch

    from drl.general import CloneConfig, clone
    from studies.dataset import load_dataset

    torch.set_num_threads(threads)
    check_paths(directories=[("--out", out_dir)])
    check_run_out(out_dir, resume, force)
    config = CloneConfig(seed=seed)
    if epochs is not None:
        config = dataclasses.replace(config, epochs=epochs)
    if validation_layouts is not None:
        config = dataclasses.replace(config, validation_layouts=validation_layouts)
    if lr is not None:
        config = dataclasses.replace(config, lr=lr)
    with training_messages():
        data = load_dataset(dataset_dir)
        clone(data, config, out_dir, resume=resume, overwrite=force)
    click.echo(f"cloned {data.layouts} layouts ({len(data.actions)} slots) into {out_dir}")


TENSORBOARD_OPTION = click.option(
    "--tensorboard",
    "tensorboard_dir",
    type=OutputPath(file_okay=False, path_type=Path),
    default=None,
    help="Also write the training curves (the logs' return, cost, energy, delay, violations, "
    "noise scale, losses, and the greedy plan's at each checkpoint) as TensorBoard scalars "
    'into this directory; needs the extra: pip install -e ".[tensorboard]".',
)


def _check_tensorboard(tensorboard_dir) -> None:
    """Refuse --tensorboard without the tensorboard package (exit 1), before any training."""
    if tensorboard_dir is None:
        return
    from drl.tensorboard_log import summary_writer_class

    try:
        summary_writer_class()
    except ImportError as error:
        raise click.ClickException(str(error)) from None


@general.command("finetune")
@click.option(
    "--policy",
    "policy_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="The policy file to start from (a clone's best_policy.pt); without it DDPG learns "
    "the general observation from scratch.",
)
@SCHEME_OPTION
@click.option(
    "--out",
    "out_dir",
    type=OutputPath(file_okay=False, path_type=Path),
    required=True,
    help="Run directory, as `uavmec train` writes it (greedy.csv: the validation layouts).",
)
@click.option("--episodes", type=click.IntRange(min=1), default=None,
              help="DDPG episodes on fresh random layouts (default: FINE_TUNING's).")  # fmt: skip
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--resume", is_flag=True, help="Continue the run in --out from its checkpoint.")
@FORCE_OPTION
@NUM_ENVS_OPTION
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True,
              help="Torch CPU threads (the log is reproducible per thread count).")  # fmt: skip
@TENSORBOARD_OPTION
def general_finetune(policy_path, scheme, out_dir, episodes, seed, resume, force, num_envs,
                     device, threads, tensorboard_dir):  # fmt: skip
    """Fine-tune a general policy (or learn one from scratch) by DDPG under the safety layer on
    fresh random layouts, keeping the checkpoint cheapest on the validation layouts."""
    import torch

    from drl import train
    from drl.general import fine_tuning_config

    if device == "cuda" and not torch.cuda.is_available():
        raise click.ClickException("--device cuda: no CUDA device is available here")
    _check_tensorboard(tensorboard_dir)
    torch.set_num_threads(threads)
    check_paths(directories=[("--out", out_dir)])
    check_run_out(out_dir, resume, force)
    changes = {"seed": seed, "device": device, "num_envs": num_envs}
    if episodes is not None:
        changes["episodes"] = episodes
    with training_messages():
        scenario = None
        if policy_path is not None:
            from drl import load_agent

            initial = load_agent(policy_path)
            scenario, scheme = initial.scenario, initial.scheme
        config = fine_tuning_config(policy_path, **changes)
        run = train(scenario, scheme, config, out_dir, resume=resume, overwrite=force,
                    tensorboard=tensorboard_dir)  # fmt: skip
    click.echo(f"{run.episodes} episodes ({run.steps} steps) in {out_dir}")


def _new_run_dir(scheme: str, seed: int) -> Path:
    """The default --out of `uavmec train`: uavmec-runs/ddpg-SCHEME-seedS-<UTC start>, with -2,
    -3, ... appended if taken; never a shipped run's directory, which `ddpg-shipped` loads."""
    import datetime

    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path("uavmec-runs") / f"ddpg-{scheme}-seed{seed}-{stamp}"
    candidate, number = base, 1
    while os.path.lexists(candidate):
        number += 1
        candidate = base.with_name(f"{base.name}-{number}")
    return candidate


def _check_train_options(changes: dict, from_run=None) -> None:
    """Refuse, in the options' words, what DDPGConfig refuses in its fields' (`from_run`: the
    config of the run --resume continues, whose settings the options did not give)."""
    where = " (the run in --out was trained so)" if from_run is not None else ""
    if changes["shield"] != "safe" and changes["reward_shaping"]:
        raise click.UsageError(
            f"--shaping needs --shield safe (the shaping's potential is the safety layer's local "
            f"cost); --shield is {changes['shield']}{where}: drop --shaping or give --no-shaping"
        )
    if changes["shield"] != "safe" and changes["num_envs"] > 1:
        raise click.UsageError(
            f"--num-envs {changes['num_envs']} needs --shield safe (the vectorised environment "
            f"is the safety layer's batch); --shield is {changes['shield']}{where}"
        )


@main.command("train")
@SCENARIO_OPTION
@SCHEME_OPTION
@click.option(
    "--episodes",
    type=click.IntRange(min=1),
    default=None,
    help="Training episodes (default: Table IV's 1000; with --resume, the run's).",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of the whole run.",
)
@click.option(
    "--out",
    "out_dir",
    type=OutputPath(file_okay=False, path_type=Path),
    default=None,
    help="Run directory: checkpoint.pt, policy.pt, log.csv. Default: a new one, "
    "uavmec-runs/ddpg-SCHEME-seedS-YYYYMMDDTHHMMSSZ in the current directory (the start time "
    "in UTC; -2, -3, ... appended if taken). A directory holding a run is refused unless "
    "--resume or --force.",
)
@click.option("--resume", is_flag=True, help="Continue the run in --out from its checkpoint.")
@FORCE_OPTION
@click.option(
    "--shield",
    type=click.Choice(["safe", "none"]),
    default="safe",
    show_default=True,
    help="The safety layer (every plan feasible), or none: the paper's agent.",
)
@click.option(
    "--shaping/--no-shaping",
    default=None,
    help="Under the layer, credit each slot with the local cost it saves (potential-based "
    "reward shaping; default: DDPGConfig's).",
)
@NUM_ENVS_OPTION
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option(
    "--threads",
    type=click.IntRange(min=1),
    default=None,
    help="Torch CPU threads (default: torch's; the log is reproducible per thread count).",
)
@TENSORBOARD_OPTION
@click.pass_context
def train_command(
    context: click.Context,
    scenario_file: Path | None,
    scheme: str,
    episodes: int | None,
    seed: int,
    out_dir: Path | None,
    resume: bool,
    force: bool,
    shield: str,
    shaping: bool | None,
    num_envs: int,
    device: str,
    threads: int | None,
    tensorboard_dir: Path | None,
) -> None:
    """Train the DDPG-based TDRA agent (Section III); print its greedy plan's evaluation.

    With --resume the run's own scenario, scheme and seed are used unless given. Without --out
    the run goes to a new directory of its own under ./uavmec-runs/ (see --out): never into the
    shipped runs/ that `ddpg-shipped` loads.
    """
    import dataclasses

    import torch

    from drl import (
        DDPGConfig,
        greedy_plan,
        load_agent,
        run_settings,
        train,
    )

    if resume and force:
        raise click.UsageError("--resume and --force exclude each other: continue the run, or "
                               "start it over")  # fmt: skip
    if resume and out_dir is None:
        raise click.UsageError("--resume needs --out, the run directory to continue")
    if device == "cuda" and not torch.cuda.is_available():
        raise click.ClickException("--device cuda: no CUDA device is available here")
    _check_tensorboard(tensorboard_dir)
    if threads is not None:
        torch.set_num_threads(threads)
    out = out_dir if out_dir is not None else _new_run_dir(scheme, seed)
    check_paths(directories=[("--out", out)])
    check_run_out(out, resume, force)
    given = {
        name: context.get_parameter_source(name) != click.core.ParameterSource.DEFAULT
        for name in ("scheme", "seed", "shield", "num_envs")
    }
    with training_messages():
        if resume:
            run_scenario, run_scheme, config = run_settings(out)
            resolved = run_scenario if scenario_file is None else read_scenario(scenario_file)
            scheme = scheme if given["scheme"] else run_scheme
            changes = {
                "episodes": config.episodes if episodes is None else episodes,
                "seed": seed if given["seed"] else config.seed,
                "shield": shield if given["shield"] else config.shield,
                "reward_shaping": config.reward_shaping if shaping is None else shaping,
                "num_envs": num_envs if given["num_envs"] else config.num_envs,
                "device": device,
            }
            _check_train_options(changes, from_run=config)
            config = dataclasses.replace(config, **changes)
        else:
            resolved = read_scenario(scenario_file)
            changes = {
                "episodes": DDPGConfig().episodes if episodes is None else episodes,
                "seed": seed,
                "shield": shield,
                "reward_shaping": (
                    (shield == "safe" and DDPGConfig().reward_shaping)
                    if shaping is None
                    else shaping
                ),
                "num_envs": num_envs,
                "device": device,
            }
            _check_train_options(changes)
            config = DDPGConfig(**changes)
        run = train(resolved, scheme, config, out, resume=resume, overwrite=force,
                    tensorboard=tensorboard_dir)  # fmt: skip
    click.echo(
        f"trained {run.episodes} episodes ({run.steps} steps) in {out}: "
        f"{run.checkpoint_path.name}, {run.policy_path.name}, {run.log_path.name}"
    )
    plan = greedy_plan(run.agent)
    click.echo(format_evaluation(evaluate(resolved, plan, scheme), resolved, "greedy policy"))
    if run.best_policy_path.exists():
        best = load_agent(run.best_policy_path, check_manifest=False)  # just written
        plan = greedy_plan(best)
        click.echo(
            format_evaluation(
                evaluate(resolved, plan, scheme),
                resolved,
                f"best greedy policy (episode {best.episodes}, {run.best_policy_path.name})",
            )
        )


@main.command("rollout")
@click.argument("checkpoint", type=click.Path(exists=True, path_type=Path))
@SCENARIO_OPTION
@PLAN_OUTPUT_OPTION
def rollout_command(checkpoint: Path, scenario_file: Path | None, output: Path) -> None:
    """Fly a trained policy (a *.pt file or run directory) greedily, in its scheme: write the
    episode as a plan, then evaluate and summarise it.

    The scenario is the one the policy was trained on unless --scenario is given.
    """
    from drl import POLICY_FILE, greedy_plan, load_agent

    policy = checkpoint / POLICY_FILE if checkpoint.is_dir() else checkpoint
    check_paths([("-o", output)], [("CHECKPOINT", policy), ("--scenario", scenario_file)])
    try:
        agent = load_agent(checkpoint)
        resolved = agent.scenario if scenario_file is None else read_scenario(scenario_file)
        plan = greedy_plan(agent, resolved)
    except (OSError, ValueError, RuntimeError) as error:
        text = str(error)  # the loader's messages name the file already; others get it here
        raise click.ClickException(
            text if str(checkpoint) in text else f"{checkpoint}: {text}"
        ) from None
    _write_plan(plan, output)
    click.echo(format_evaluation(evaluate(resolved, plan, agent.scheme), resolved, str(output)))


# --- bound ------------------------------------------------------------------------------------
@main.command("bound")
@SCENARIO_OPTION
@SCHEME_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print the bound and its parts as JSON.")
@click.option(
    "--method",
    type=click.Choice(["auto", "exact", "relaxed"]),
    default="auto",
    show_default=True,
    help="exact: over every set of users (K <= 10); relaxed: over set sizes (any K, delay "
    "only); auto: exact up to 10 users, relaxed beyond.",
)
@click.option(
    "--plan",
    "plan_file",
    metavar="PLAN.csv",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="A plan (the best known, e.g. from `uavmec optimize -o`): also print its cost and its "
    "certified gap, cost / bound - 1, at most how far it is from the best plan.",
)
def bound_command(
    scenario_file: Path | None, scheme: str, as_json: bool, method: str, plan_file: Path | None
) -> None:
    """A certified lower bound on the cost U_c of every feasible plan (docs/lower-bound.md):
    its value, its delay and energy parts, the steps they rest on and the time it took; with
    --plan, how far that plan can be from the best one."""
    from solvers.bound import certified_gap, lower_bound

    resolved = read_scenario(scenario_file)
    judged = None
    if plan_file is not None:
        plan = read_plan(plan_file, resolved)
        try:
            judged = evaluate(resolved, plan, scheme)
        except PlanError as error:
            raise click.ClickException(f"{plan_file}: {error}") from None
    try:
        bound = lower_bound(resolved, scheme, method=method)
    except ValueError as error:
        raise click.ClickException(str(error)) from None
    plan_entry = None
    if judged is not None:
        plan_entry = {
            "file": str(plan_file),
            "cost": judged.cost,
            "feasible": judged.feasible,
            # an infeasible plan may undercut the bound: it has no gap
            "gap_to_bound": certified_gap(judged.cost, bound.value) if judged.feasible else None,
        }
    if as_json:
        entries = bound.to_dict()
        if plan_entry is not None:
            entries["plan"] = plan_entry
        click.echo(json.dumps(entries, indent=2, allow_nan=False))
        return
    order = " ".join(map(str, bound.order)) if bound.order else "none (over set sizes)"
    lines = [
        f"lower bound on U_c, scheme {scheme}: {bound.value:.6g}",
        f"  delay part   {bound.delay_part:.6g} (T_c >= {bound.delay_s:.6g} s)",
        f"  energy part  {bound.energy_part:.6g}",
        f"  argument     {bound.method}, completion order {order}",
        f"  time         {bound.seconds:.3g} s",
    ]
    if bound.insecure_users:
        lines.append(
            "  no secure rate (the eavesdropper's worst-case gain is infinite): users "
            + " ".join(map(str, bound.insecure_users))
        )
    for part, steps in bound.arguments.items():
        lines.append(f"  {part} part rests on:")
        lines += [f"    - {step}" for step in steps]
    if plan_entry is not None:
        if plan_entry["feasible"]:
            gap = plan_entry["gap_to_bound"]
            lines.append(
                f"plan {plan_file}: cost {judged.cost:.6g}, certified gap "
                + ("undefined (bound 0)" if gap != gap else f"{gap:.2%}")
                + " (cost / bound - 1: at most this far above the best plan)"
            )
        else:
            lines.append(
                f"plan {plan_file}: cost {judged.cost:.6g}, infeasible (`uavmec evaluate` says "
                "what breaks), so no gap"
            )
    click.echo("\n".join(lines))


# --- optimize ---------------------------------------------------------------------------------
@main.command("optimize")
@SCENARIO_OPTION
@SCHEME_OPTION
@PLAN_OUTPUT_OPTION
@click.option(
    "--history",
    "history_file",
    type=OutputPath(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the optimiser's record of every step (CSV).",
)
@click.option(
    "--max-iter",
    type=click.IntRange(min=0),
    default=None,
    help="Most BCD rounds [default: SCASettings' 20].",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of the window grid.",
)
@click.option(
    "--start",
    "start_file",
    metavar="PLAN.csv",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Polish this feasible plan (a learner's, say) instead of the heuristics' start "
    "(with --starts above 1: besides them).",
)
@click.option(
    "--starts",
    type=click.IntRange(min=1),
    default=None,
    help="Run from this many starts and keep the cheapest result: the heuristics' start, then "
    "serial plans of the lower bound's ranked completion orders [default: SCASettings' 1].",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Processes the starts run in side by side (the result does not depend on it).",
)
def optimize_command(
    scenario_file: Path | None,
    scheme: str,
    output: Path,
    history_file: Path | None,
    max_iter: int | None,
    seed: int,
    start_file: Path | None,
    starts: int | None,
    workers: int,
) -> None:
    """SCA/BCD optimiser: improve a feasible plan over power, CPU and trajectory.

    Starts from the better heuristic plan, or from --start's plan. Prints a line per round
    (true cost, worst violation among the round's candidates), then writes the best plan found
    and evaluates it.
    """
    import logging

    from solvers.sca import NoFeasiblePlanError, SCASettings, optimize

    check_paths(
        [("-o", output), ("--history", history_file)],
        [("--start", start_file), ("--scenario", scenario_file)],
    )
    resolved = read_scenario(scenario_file)
    start = None if start_file is None else read_plan(start_file, resolved)
    limits = {} if max_iter is None else {"max_iter": max_iter}
    if starts is not None:
        limits["starts"] = starts
    settings = SCASettings(seed=seed, **limits)
    # The optimiser logs a line per round; show them on stderr while it runs.
    progress = logging.getLogger("solvers.sca")
    handler = logging.StreamHandler(sys.stderr)
    progress.addHandler(handler)
    level = progress.level
    progress.setLevel(logging.INFO)
    try:
        result = optimize(resolved, scheme, settings, start=start, workers=workers)
    except NoFeasiblePlanError as error:
        where = "" if start_file is None else f"{start_file}: "
        raise click.ClickException(f"{where}{error}") from None
    finally:
        progress.removeHandler(handler)
        progress.setLevel(level)
    # The plan and its history are replaced together: Ctrl-C or a full disk while either is
    # written leaves both files as they were.
    outputs = [output] if history_file is None else [output, history_file]
    with writing(output), atomic_paths(*outputs) as temporaries:
        with writing(output):
            result.plan.to_csv(temporaries[0])
        if history_file is not None:
            with writing(history_file):
                result.write_history(temporaries[1])
    click.echo(f"wrote {output} ({result.plan.num_slots} slots)")
    if history_file is not None:
        click.echo(f"wrote {history_file} ({len(result.history)} records)")
    timings = result.timings
    for outcome in result.starts:
        reached = "no feasible start" if outcome.cost != outcome.cost else (
            f"{outcome.start_cost:.6g} -> {outcome.cost:.6g} in {outcome.iterations} round(s)"
        )  # fmt: skip
        click.echo(f"start {outcome.method}: {reached}, {outcome.seconds:.3g} s")
    given = start_file is not None and result.start_method == "given plan"
    origin = str(start_file) if given or (start_file is not None and not result.starts) else (
        result.start_method
    )  # fmt: skip
    click.echo(
        f"started from {origin} (cost {result.start_cost:.6g}); {result.iterations} "
        f"round(s), {result.stop_reason}; {timings.total_s:.3g} s ({timings.solves} solves: "
        f"solver {timings.solver_s:.3g} s, cvxpy {timings.cvxpy_s:.3g} s, one-off compilation "
        f"{timings.compile_s:.3g} s)"
    )
    click.echo(format_evaluation(result.evaluation, resolved, str(output)))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
