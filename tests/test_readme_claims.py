"""The documentation's numbers about the deterministic methods, recomputed from the library.

The numbers were the README's; they now live in the documentation pages under docs/ (the README
links to them), and every one of them that is checked here comes from a committed data file
(``docs/data/*.csv``): a generated table's from that table's file (`recorded`), a sentence's from
``docs/data/claims.csv``, one row per number, which the sentence shows through an inline value
(``<!-- value: NAME -->...<!-- end value -->``, `claimed`). `docs/make_results.py` writes both
into the pages and tests/test_results_pages.py holds the pages to the files, so rewording a
sentence breaks no test; no test reads a number out of prose. The tests compute the numbers on
the paper's scenario (or the seeded layouts named) and compare them at the precision the file
records (`as_printed`): an edit of a data file or of the code that makes the two disagree fails
here.

Not recomputed here (they come from learned runs, from studies on disk or from timings, or take
minutes): the DDPG, TD3, SAC and PPO results, the study tables and figures (except the all-local
points, which are deterministic and cheap), SCA/BCD on the ten random layouts (8-24 s each),
SCA/BCD polishing a given plan (15-25 s each), the bound benchmark's order-following plan, and
every time and speed-up: the ``measured`` rows of docs/data/claims.csv, records not rerun, whose
commits docs/make_results.py names.
"""

import csv
import dataclasses
import math
from pathlib import Path

import pytest

from model.evaluate import evaluate
from model.propulsion import (
    cheapest_propulsion_power_w,
    economical_speed_mps,
    propulsion_power_w,
)
from model.scenario import with_random_users
from solvers.baselines import (
    InfeasiblePlanError,
    fly_and_serve_plan,
    local_plan,
    shared_hover_plan,
)
from solvers.bound import lower_bound
from solvers.sca import SCASettings, optimize
from solvers.sca.context import Context
from solvers.sca.start import starting_plan

DOCS = Path(__file__).resolve().parents[1] / "docs"
DATA = DOCS / "data"  # the data files of the pages' generated numbers (docs/make_results.py)
SCHEMES = ("noma", "tdma")
RANDOM_LAYOUTS = range(10)  # the pages' "10 seeded random layouts": seeds 0-9
# The pages' numbers were computed on another machine, whose kernels round the last bit
# differently (see tests/test_reproduce.py): its printed digits are the tolerance. The closed-form
# values lie at least 9.7e-7 relative from a rounding boundary (measured). SCA/BCD's do not hold
# to their digits: on the paper's NOMA scenario it stops after its 20 rounds, and its trust
# region's accept and reject decisions follow the last bit of libm's exp and log (its cost moved
# by 3.5e-4 relative, 15.3928 to 15.3981, across four kernel sets here): they meet the pages to
# SCA_RTOL beyond their printed digits.
pytestmark = pytest.mark.reference
SCA_RTOL = 1e-3


# --- reading the data files ---------------------------------------------------------------------
def recorded(name: str) -> list[dict[str, str]]:
    """The rows of the data file ``docs/data/NAME.csv`` behind a generated table, each value as
    written there (its digits are the precision it was recorded at)."""
    with (DATA / f"{name}.csv").open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def claimed(*names: str) -> tuple[str, ...]:
    """The values of the claims `names` of ``docs/data/claims.csv`` (the numbers the pages'
    sentences show), each as written there; a claim it lacks fails."""
    values = {row["claim"]: row["value"] for row in recorded("claims")}
    missing = [name for name in names if name not in values]
    assert not missing, f"docs/data/claims.csv has no claim {missing}"
    return tuple(values[name] for name in names)


def as_printed(value: float, printed: str) -> str:
    """`value` rounded to as many decimals as `printed` has: ``as_printed(27.53, "27.5")``."""
    decimals = len(printed.partition(".")[2])
    return f"{value:.{decimals}f}"


def assert_printed(values, printed, spreads=None) -> None:
    """Each value, rounded as its data file prints it, is what the file says; a value given a
    spread (how far it moves from one machine to another) may be that far beyond the digits."""
    spreads = [0.0] * len(printed) if spreads is None else spreads

    def shown(value, printed, spread):
        half_unit = 0.5 * 10.0 ** -len(printed.partition(".")[2])
        near = spread > 0.0 and abs(value - float(printed)) <= half_unit + spread
        return printed if near else as_printed(value, printed)

    computed = tuple(shown(*row) for row in zip(values, printed, spreads, strict=True))
    assert computed == tuple(printed), f"computed {computed}, the data file says {tuple(printed)}"


def percent(ratio: float) -> float:
    """A ratio as the pages' percentages: 1.189 -> 18.9."""
    return 100.0 * (ratio - 1.0)


def sca_spread(cost: float) -> float:
    """How far an SCA/BCD cost may move from one machine to another (`SCA_RTOL`)."""
    return SCA_RTOL * cost


# --- what the tests share -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def heuristics(scenario):
    """(method, scheme) -> the evaluation of that heuristic's plan on the paper's scenario."""
    made = {"local": evaluate(scenario, local_plan(scenario))}
    for name, make in (("fly-and-serve", fly_and_serve_plan), ("shared-hover", shared_hover_plan)):
        for scheme in SCHEMES:
            made[name, scheme] = evaluate(scenario, make(scenario, scheme), scheme)
    return made


@pytest.fixture(scope="module")
def sca(scenario):
    """scheme -> SCA/BCD at its default settings from its own start (about 8 s a scheme)."""
    return {scheme: optimize(scenario, scheme, SCASettings()) for scheme in SCHEMES}


@pytest.fixture(scope="module")
def bounds(scenario):
    """scheme -> the lower bound on the paper's scenario (about 2 s a scheme)."""
    return {scheme: lower_bound(scenario, scheme) for scheme in SCHEMES}


# --- "Scenarios": the default scenario is feasible ----------------------------------------------
def test_fly_and_serve_and_endurance_on_the_default_scenario(scenario, heuristics):
    """docs/scenarios.md: fly-and-serve's missions, all-local's cost and the endurance."""
    printed = claimed(
        "fly-and-serve-noma-slots",
        "fly-and-serve-noma-energy",
        "uav-energy-budget",
        "fly-and-serve-noma-cost",
        "fly-and-serve-tdma-slots",
        "fly-and-serve-tdma-energy",
        "fly-and-serve-tdma-cost",
        "local-cost",
        "hover-endurance",
        "economical-endurance",
        "economical-speed",
    )
    noma, tdma = heuristics["fly-and-serve", "noma"], heuristics["fly-and-serve", "tdma"]
    assert noma.feasible and tdma.feasible
    budget_j = scenario.uav_energy_budget_j
    assert_printed(
        (
            noma.num_slots,
            noma.uav_energy_j / 1e3,
            budget_j / 1e3,
            noma.cost,
            tdma.num_slots,
            tdma.uav_energy_j / 1e3,
            tdma.cost,
            heuristics["local"].cost,
            budget_j / propulsion_power_w(0.0, scenario),
            budget_j / cheapest_propulsion_power_w(scenario),
            economical_speed_mps(scenario),
        ),
        printed,
    )


# --- "Baselines" --------------------------------------------------------------------------------
def test_the_local_baseline(scenario, heuristics):
    slots, delay_s, energy_j, cost = claimed(
        "local-slots", "local-user-delay", "local-user-energy", "local-cost"
    )
    local = heuristics["local"]
    assert local.feasible and local.uav_energy_j == 0.0
    assert_printed((local.num_slots, local.cost), (slots, cost))
    for user_delay_s, user_energy_j in zip(local.user_delay_s, local.user_energy_j, strict=True):
        assert_printed((user_delay_s, user_energy_j), (delay_s, energy_j))  # every user's


def test_shared_hover_costs_on_the_paper_scenario(heuristics):
    printed = claimed("shared-hover-noma-cost", "shared-hover-tdma-cost")
    noma, tdma = heuristics["shared-hover", "noma"], heuristics["shared-hover", "tdma"]
    assert noma.feasible and tdma.feasible
    assert_printed((noma.cost, tdma.cost), printed)


def test_where_the_heuristics_are_feasible(scenario):
    """docs/baselines.md and docs/sca.md: on how many of the seeded layouts each heuristic is
    feasible."""
    layouts, out_of_energy = claimed("random-layouts", "fly-and-serve-tdma-energy-short")
    assert int(layouts) == len(RANDOM_LAYOUTS)
    energy_short = 0
    for seed in RANDOM_LAYOUTS:
        layout = with_random_users(scenario, seed)
        assert evaluate(layout, fly_and_serve_plan(layout, "noma"), "noma").feasible, seed
        for scheme in SCHEMES:
            assert evaluate(layout, shared_hover_plan(layout, scheme), scheme).feasible, seed
        try:
            fly_and_serve_plan(layout, "tdma")
        except InfeasiblePlanError as refused:  # the plan it built comes with the refusal
            energy_short += refused.evaluation.violations["uav_energy"].slots > 0
    assert energy_short == int(out_of_energy)


def test_loitering_against_hovering(scenario):
    printed = claimed("economical-speed", "economical-power", "hover-power")
    assert_printed(
        (
            economical_speed_mps(scenario),
            cheapest_propulsion_power_w(scenario),
            propulsion_power_w(0.0, scenario),
        ),
        printed,
    )


# --- "The SCA/BCD optimiser" --------------------------------------------------------------------
def test_sca_on_the_paper_scenario(heuristics, sca):
    """docs/sca.md's table on the paper scenario, from its data file (the times beside it are
    measurements, not rerun)."""
    rows = {row["scheme"]: row for row in recorded("sca-paper")}
    assert sorted(rows) == sorted(SCHEMES)
    assert sca["noma"].start_method == "serial (1, 3, 2, 5, 4)"
    assert sca["tdma"].start_method == "shared-hover"
    for scheme in SCHEMES:
        row, result = rows[scheme], sca[scheme]
        assert result.evaluation.feasible
        assert result.start_method.partition(" (")[0] == row["start"]
        assert result.stop_reason.startswith(row["stop"]), result.stop_reason
        assert_printed(
            (
                heuristics["local"].cost,
                result.cost,
                result.start_cost,
                percent(result.cost / result.start_cost),
            ),
            (row["local_cost"], row["cost"], row["start_cost"], row["change_pct"]),
            (
                0.0,
                sca_spread(result.cost),
                0.0,
                100.0 * sca_spread(result.cost) / result.start_cost,
            ),
        )
        assert_printed((result.iterations, result.timings.solves), (row["rounds"], row["solves"]))


def test_sca_starts_on_the_random_layouts(scenario):
    """The starts of docs/sca.md's table on the random layouts (its data file, column
    `start_cost`): the better feasible heuristic, as the optimiser picks it (`starting_plan`).
    The costs after optimisation take 8-24 s each and are not rerun."""
    rows = recorded("sca-random-layouts")
    for scheme in SCHEMES:
        starts = {int(row["seed"]): row["start_cost"] for row in rows if row["scheme"] == scheme}
        assert sorted(starts) == list(RANDOM_LAYOUTS), scheme
        for seed, printed in sorted(starts.items()):
            layout = with_random_users(scenario, seed)
            start = starting_plan(Context.build(layout, scheme, SCASettings()))
            assert start.evaluation.feasible
            assert as_printed(start.evaluation.cost, printed) == printed, (scheme, seed)


def test_the_starts_of_the_polishing_examples(scenario, heuristics, sca):
    """The starts of the polishing examples (docs/sca.md); the polished costs (20 rounds from each
    start, 15-25 s apiece) are measurements, not rerun here."""
    noma_start, tdma_start, sca_noma, sca_tdma = claimed(
        "polish-fly-and-serve-noma-start",
        "polish-fly-and-serve-tdma-start",
        "sca-noma-cost",
        "sca-tdma-cost",
    )
    assert_printed(
        (
            heuristics["fly-and-serve", "noma"].cost,
            heuristics["fly-and-serve", "tdma"].cost,
            sca["noma"].cost,
            sca["tdma"].cost,
        ),
        (noma_start, tdma_start, sca_noma, sca_tdma),
        (0.0, 0.0, sca_spread(sca["noma"].cost), sca_spread(sca["tdma"].cost)),
    )
    from test_sca_start_plan import plan_with_local_tail  # the test docs/sca.md cites

    for scheme in SCHEMES:
        early, slots, start_cost = claimed(
            *(f"polish-tail-{scheme}-{part}" for part in ("cut", "slots", "start"))
        )
        serving = shared_hover_plan(scenario, scheme).num_slots - int(early)
        start = plan_with_local_tail(scenario, scheme, serving)
        judged = evaluate(scenario, start, scheme)
        assert judged.feasible
        assert_printed((start.num_slots, judged.cost), (slots, start_cost))


# --- "The lower bound" --------------------------------------------------------------------------
def test_the_lower_bound_table(heuristics, sca, bounds):
    """docs/bound.md's table, from its data file: every cell recomputed."""
    rows = {row["scheme"]: row for row in recorded("bound-paper")}
    assert sorted(rows) == sorted(SCHEMES)
    columns = (
        "bound",
        "delay_part",
        "energy_part",
        "sca_cost",
        "sca_gap_pct",
        "shared_hover_cost",
        "shared_hover_gap_pct",
    )
    for scheme in SCHEMES:
        printed = tuple(rows[scheme][column] for column in columns)
        bound, optimised = bounds[scheme], sca[scheme].cost
        hover = heuristics["shared-hover", scheme].cost
        assert bound.value <= optimised and bound.value <= hover
        assert math.isclose(bound.delay_part + bound.energy_part, bound.value)
        computed = (
            bound.value,
            bound.delay_part,
            bound.energy_part,
            optimised,
            percent(optimised / bound.value),
            hover,
            percent(hover / bound.value),
        )
        spread = sca_spread(optimised)
        assert_printed(computed, printed, (0, 0, 0, spread, 100 * spread / bound.value, 0, 0))
    (order,) = claimed("bound-noma-order")  # docs/bound.md's sentence, "users 1, 3, ..."
    assert bounds["noma"].order == tuple(int(user) for user in order.split(", "))
    # docs/baselines.md: the serial plan in that order, SCA/BCD's NOMA start, and its cost
    assert sca["noma"].start_method == f"serial ({order})"
    assert_printed((sca["noma"].start_cost,), claimed("serial-noma-cost"))


# --- "The environment" --------------------------------------------------------------------------
def test_the_environment_normalisers(scenario):
    """docs/drl.md: R^sec_max ("a fifth of that TDMA") and the slots the budget lasts."""
    from drl.env import peak_secrecy_rate_bps

    noma, slots = claimed("peak-secrecy-rate-noma", "economical-slots")
    assert as_printed(peak_secrecy_rate_bps(scenario, "noma") / 1e6, noma) == noma
    tdma = peak_secrecy_rate_bps(scenario, "tdma")
    assert math.isclose(tdma, peak_secrecy_rate_bps(scenario, "noma") / scenario.num_users)
    economical_slots = scenario.uav_energy_budget_j / (
        cheapest_propulsion_power_w(scenario) * scenario.slot_s
    )
    assert as_printed(economical_slots, slots) == slots


# --- numbers the pages repeat as references ----------------------------------------------------
def test_the_references_beside_the_learners(heuristics, sca):
    """Where docs/drl.md holds the learners against the deterministic methods: its tables'
    references (their data file, docs/data/references.csv) and two sentences (their numbers in
    docs/data/claims.csv)."""
    references = {(row["method"], row["scheme"]): row for row in recorded("references")}
    assert len(references) == 7  # all-local, and three methods in both schemes
    for scheme in SCHEMES:
        cost = sca[scheme].cost
        printed = (references["shared-hover", scheme]["cost"], references["sca", scheme]["cost"])
        assert_printed(
            (heuristics["shared-hover", scheme].cost, cost), printed, (0, sca_spread(cost))
        )
        fly = references["fly-and-serve", scheme]
        made = heuristics["fly-and-serve", scheme]
        assert made.feasible
        assert_printed((made.cost, made.num_slots), (fly["cost"], fly["slots"]))
    local = references["local", "none"]
    assert heuristics["local"].feasible
    assert_printed(
        (heuristics["local"].cost, heuristics["local"].num_slots), (local["cost"], local["slots"])
    )
    # the two sentences' numbers (issue 10's targets, SCA/BCD's own NOMA result), which
    # docs/baselines.md and docs/sca.md show too: docs/data/claims.csv's
    targets = claimed("shared-hover-noma-cost", "shared-hover-tdma-cost")
    assert_printed(
        (heuristics["shared-hover", "noma"].cost, heuristics["shared-hover", "tdma"].cost),
        targets,
    )
    own_start = claimed("sca-noma-cost")
    assert_printed((sca["noma"].cost,), own_start, (sca_spread(sca["noma"].cost),))


# --- the figures' all-local points (the only deterministic ones; the rest are studies) ----------
def test_the_local_points_of_the_figures(scenario):
    def local_cost(**changes):
        changed = dataclasses.replace(scenario, **changes)
        return evaluate(changed, local_plan(changed)).cost

    levels = ("low", "mid", "high")
    weights = claimed(*(f"fig4-w1-{level}" for level in levels))
    printed = claimed(*(f"fig4-local-{level}" for level in levels))
    assert_printed([local_cost(energy_weight=float(w)) for w in weights], printed)  # Fig. 4
    smallest, largest = claimed("fig6-task-smallest", "fig6-task-largest")
    printed = claimed("fig6-local-smallest", "fig6-local-largest")
    sizes = (float(smallest) * 1e6, float(largest) * 1e6)
    assert_printed([local_cost(task_bits=bits) for bits in sizes], printed)  # Fig. 6


# --- docs/sca.md: the loitering start where hovering overspends the budget -----------------------
def test_loitering_heuristics_on_ten_users(scenario):
    """docs/sca.md: with ten random users (random layout 0, NOMA) both hovering heuristics
    overspend the UAV's budget and their loitering versions are feasible, using 17.0-17.2 kJ."""
    low, high = claimed("loiter-k10-energy-low", "loiter-k10-energy-high")
    layout = with_random_users(scenario, 0, num_users=10)
    used = []
    for make in (fly_and_serve_plan, shared_hover_plan):
        with pytest.raises(InfeasiblePlanError):
            make(layout, "noma")
        judged = evaluate(layout, make(layout, "noma", loiter=True), "noma")
        assert judged.feasible
        used.append(judged.uav_energy_j / 1e3)
    assert_printed((min(used), max(used)), (low, high))


# --- docs/drl.md: the shaped runs' polished plans -------------------------------------------------
def test_the_shaped_runs_polished_plans(scenario):
    """docs/data/ddpg-shaped-polished.csv: the cost of each shaped run's committed
    `polished_plan.csv`, judged again (every plan feasible)."""
    from model.plan import Plan

    runs = DOCS.parent / "runs" / "shaped"
    for row in recorded("ddpg-shaped-polished"):
        scheme = row["run"].split("-")[1]
        plan = Plan.from_csv(runs / row["run"] / "polished_plan.csv", scenario)
        judged = evaluate(scenario, plan, scheme)
        assert judged.feasible, row["run"]
        assert_printed((judged.cost,), (row["polished_cost"],))
