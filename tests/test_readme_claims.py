"""The documentation's numbers about the deterministic methods, recomputed from the library.

The numbers were the README's; they now live in the documentation pages under docs/ (the README
links to them). Where a page's table is generated from a data file (`docs/make_results.py`,
``docs/data/*.csv``), the test reads the numbers from that file (`recorded`), and
tests/test_results_pages.py holds the page to the file: rewording the page breaks no test. Where
a number has no data file (it is stated in a sentence or a typed-in table), the test reads it out
of the sentence that states it (`stated`). Either way it computes the numbers on the paper's
scenario (or the seeded layouts named) and compares them at the precision the file or page
prints (`as_printed`): an edit of a data file, a page or the code that makes the two disagree
fails here. A sentence that is reworded (or moved to another page) fails too, with the sentence
it looked for and the page, so that the test is updated with it.

Not recomputed here (they come from learned runs, from studies on disk or from timings, or take
minutes): the DDPG, TD3, SAC and PPO results, the study tables and figures (except the all-local
points, which are deterministic and cheap), SCA/BCD on the ten random layouts (8-24 s each),
SCA/BCD polishing a given plan (15-25 s each), the bound benchmark's order-following plan, and
every time and speed-up.
"""

import csv
import dataclasses
import math
import re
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
SCENARIOS = DOCS / "scenarios.md"  # "Scenarios": the default scenario is feasible
BASELINES = DOCS / "baselines.md"  # the heuristics
SCA_PAGE = DOCS / "sca.md"  # the SCA/BCD optimiser
BOUND_PAGE = DOCS / "bound.md"  # the lower bound
DRL_PAGE = DOCS / "drl.md"  # the DDPG agent, its environment and its measured runs
RESULTS = DOCS / "results.md"  # the paper's figures
DATA = DOCS / "data"  # the data files of the pages' generated tables (docs/make_results.py)
NUMBER = r"(-?\d+(?:\.\d+)?)"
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


# --- reading the pages --------------------------------------------------------------------------
def _flat(text: str) -> str:
    """`text` with every run of whitespace (the page's line breaks) one space."""
    return " ".join(text.split())


def stated_all(page: Path, template: str) -> list[tuple[str, ...]]:
    """Every place the documentation page `page` says `template`, as the numbers it states there.

    Parameters
    ----------
    page : Path
        The page under docs/ that states the numbers.
    template : str
        The page's words, each number replaced by ``{}``; line breaks and runs of spaces in
        the page match a single space here.

    Returns
    -------
    list of tuple of str
        One tuple per occurrence: the numbers as printed, in order.
    """
    literal = [re.escape(part) for part in _flat(template).split("{}")]
    found = re.findall(NUMBER.join(literal), _flat(page.read_text(encoding="utf-8")))
    return [(match,) if isinstance(match, str) else match for match in found]


def stated(page: Path, template: str) -> tuple[str, ...]:
    """The numbers of `template` (see `stated_all`), which `page` must say exactly once."""
    found = stated_all(page, template)
    where = page.relative_to(DOCS.parent)
    assert len(found) == 1, f"{where} says this {len(found)} times, not once: {template!r}"
    return found[0]


def recorded(name: str) -> list[dict[str, str]]:
    """The rows of the data file ``docs/data/NAME.csv`` behind a generated table, each value as
    written there (its digits are the precision it was recorded at)."""
    with (DATA / f"{name}.csv").open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def as_printed(value: float, printed: str) -> str:
    """`value` rounded to as many decimals as `printed` has: ``as_printed(27.53, "27.5")``."""
    decimals = len(printed.partition(".")[2])
    return f"{value:.{decimals}f}"


def assert_printed(values, printed, spreads=None) -> None:
    """Each value, rounded as the page prints it, is what the page says; a value given a
    spread (how far it moves from one machine to another) may be that far beyond the digits."""
    spreads = [0.0] * len(printed) if spreads is None else spreads

    def shown(value, printed, spread):
        half_unit = 0.5 * 10.0 ** -len(printed.partition(".")[2])
        near = spread > 0.0 and abs(value - float(printed)) <= half_unit + spread
        return printed if near else as_printed(value, printed)

    computed = tuple(shown(*row) for row in zip(values, printed, spreads, strict=True))
    assert computed == tuple(printed), f"computed {computed}, the page says {tuple(printed)}"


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
    printed = stated(
        SCENARIOS,
        "NOMA in {} slots ({} kJ of the {} kJ budget, cost {}) and TDMA in {} slots ({} kJ, "
        "cost {}), against {} for all-local computing (`tests/test_readme_claims.py`). Flight "
        "endurance is {} s in hover and {} s at the most economical speed, {} m/s.",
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
    printed = stated(
        BASELINES,
        "`local`: {} slots at the defaults, delay L_k C_k / F_max = {} s per user, {} J per "
        "user, cost {}.",
    )
    slots, delay_s, energy_j, cost = printed
    local = heuristics["local"]
    assert local.feasible and local.uav_energy_j == 0.0
    assert_printed((local.num_slots, local.cost), (slots, cost))
    for user_delay_s, user_energy_j in zip(local.user_delay_s, local.user_energy_j, strict=True):
        assert_printed((user_delay_s, user_energy_j), (delay_s, energy_j))  # every user's


def test_shared_hover_costs_on_the_paper_scenario(heuristics):
    printed = stated(BASELINES, "(paper scenario: {} NOMA, {} TDMA)")
    noma, tdma = heuristics["shared-hover", "noma"], heuristics["shared-hover", "tdma"]
    assert noma.feasible and tdma.feasible
    assert_printed((noma.cost, tdma.cost), printed)


def test_where_the_heuristics_are_feasible(scenario):
    (layouts,) = stated(BASELINES, "and, for NOMA, on the {} seeded random layouts we tried")
    assert int(layouts) == len(RANDOM_LAYOUTS)
    (also,) = stated(
        BASELINES, "is feasible on the paper's and the {} random layouts in both schemes"
    )
    assert int(also) == len(RANDOM_LAYOUTS)
    out_of_energy, tried, shared = stated(
        SCA_PAGE,
        "With TDMA fly-and-serve runs out of UAV energy on {} of the {} seeded layouts; the "
        "shared hover point serves all K shares at once and is feasible on all {}, in both "
        "schemes.",
    )
    assert int(tried) == int(shared) == len(RANDOM_LAYOUTS)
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
    printed = stated(
        BASELINES,
        "at a waypoint the UAV flies one slot out and one back at the economical speed ({} m/s, "
        "{} W) instead of hovering ({} W)",
    )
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
    noma_start, _, _, tdma_start, _, _, sca_noma, sca_tdma = stated(
        SCA_PAGE,
        "Paper layout, 20 rounds, from fly-and-serve: NOMA {} to {} ({} s), TDMA {} to {} ({} s), "
        "against {} and {} from the optimiser's own start (the serial plan in NOMA, shared-hover "
        "in TDMA).",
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

    printed = stated(
        SCA_PAGE,
        "NOMA, cut {} slots early ({} slots), {} to {}, every task now done before the UAV "
        "leaves; TDMA, cut {} early ({} slots), {} to {}, a {}-slot tail kept.",
    )
    for scheme, (early, slots, start_cost) in zip(
        SCHEMES, (printed[0:3], printed[4:7]), strict=True
    ):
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
    order = stated(BOUND_PAGE, "In NOMA the bound's completion order (users {}, {}, {}, {}, {})")
    assert bounds["noma"].order == tuple(int(user) for user in order)


# --- "The environment" --------------------------------------------------------------------------
def test_the_environment_normalisers(scenario):
    from drl.env import peak_secrecy_rate_bps

    (noma,) = stated(
        DRL_PAGE, "no secrecy rate of the scheme exceeds it ({} Mbit/s NOMA, a fifth of that"
    )
    assert as_printed(peak_secrecy_rate_bps(scenario, "noma") / 1e6, noma) == noma
    tdma = peak_secrecy_rate_bps(scenario, "tdma")
    assert math.isclose(tdma, peak_secrecy_rate_bps(scenario, "noma") / scenario.num_users)
    (slots,) = stated(DRL_PAGE, "above the ~{} slots the budget lasts at the most economical speed")
    economical_slots = scenario.uav_energy_budget_j / (
        cheapest_propulsion_power_w(scenario) * scenario.slot_s
    )
    assert as_printed(economical_slots, slots) == slots


# --- numbers the pages repeat as references ----------------------------------------------------
def test_the_references_beside_the_learners(heuristics, sca):
    """Where docs/drl.md holds the learners against the deterministic methods: its tables'
    references (their data file, docs/data/references.csv) and two sentences."""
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
    targets = stated(DRL_PAGE, "issue 10 (NOMA mean <= {}, TDMA mean <= {})")
    assert_printed(
        (heuristics["shared-hover", "noma"].cost, heuristics["shared-hover", "tdma"].cost),
        targets,
    )
    (own_start,) = stated(DRL_PAGE, "polished_plan.csv`; SCA/BCD from its heuristic start {})")
    assert_printed((sca["noma"].cost,), (own_start,), (sca_spread(sca["noma"].cost),))


# --- the figures' all-local points (the only deterministic ones; the rest are studies) ----------
def test_the_local_points_of_the_figures(scenario):
    def local_cost(**changes):
        changed = dataclasses.replace(scenario, **changes)
        return evaluate(changed, local_plan(changed)).cost

    weights = stated(RESULTS, "reproduces at every w1 for SCA/BCD (w1 = {} / {} / {}:")
    printed = stated(RESULTS, "Local {} / {} / {}) and for the 30-episode DDPG")
    assert_printed([local_cost(energy_weight=float(w)) for w in weights], printed)  # Fig. 4
    smallest, largest = stated(RESULTS, "(`uavmec study data-size`: L_k from {} to {} Mbit)")
    printed = stated(RESULTS, "Local {} to {}. DDPG's points")
    sizes = (float(smallest) * 1e6, float(largest) * 1e6)
    assert_printed([local_cost(task_bits=bits) for bits in sizes], printed)  # Fig. 6
