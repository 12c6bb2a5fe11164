"""The certified lower bound of `solvers.bound` (issue 11).

The bound must hold for every feasible plan: the property test below draws layouts and
scenario parameters within their ranges and checks it against every feasible plan the project
can make (the heuristics, random feasible perturbations of them, SCA/BCD on fixed cases); the
K = 1 case is checked against a value worked out by hand; and the pieces of the argument
(gain ceilings, the NOMA vertex bound, the least propulsion power) against the model itself.
"""

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from model.channel import ground_to_air_gain
from model.computing import FINISHED_BELOW_BITS, local_bits
from model.evaluate import evaluate
from model.plan import Plan, PlanError
from model.propulsion import propulsion_power_w
from model.rates import eve_channels
from model.scenario import Scenario, with_random_users
from model.transition import gains_to_uav, slot_rates
from solvers.baselines import (
    InfeasiblePlanError,
    NoFeasiblePlanError,
    fly_and_serve_plan,
    local_plan,
    shared_hover_plan,
)
from solvers.bound import (
    EXACT_MAX_USERS,
    cell_gain_ceiling,
    count_slots,
    least_propulsion_power_w,
    lower_bound,
    vertex_sum_ceiling_bits,
)

SCHEMES = ("noma", "tdma")


# --- plans to check the bound against ----------------------------------------------------------
def with_local_tail(scenario, plan: Plan, scheme: str) -> Plan:
    """The plan, then enough slots with the UAV gone and every CPU at F_max to finish the data
    it leaves (a mission that ends early, docs/model.md rule 9)."""
    left = evaluate(scenario, plan, scheme).user_unfinished_bits.max()
    if left <= 0.0:
        return plan
    per_slot = local_bits(scenario.max_user_cpu_hz, scenario.slot_s, scenario.user_cycles_per_bit)
    extra = math.ceil(left / per_slot) + 1
    k = scenario.num_users
    return Plan(
        positions_m=np.vstack([plan.positions_m, np.tile(plan.positions_m[-1], (extra, 1))]),
        tx_power_w=np.vstack([plan.tx_power_w, np.zeros((extra, k))]),
        cpu_hz=np.vstack([plan.cpu_hz, np.full((extra, k), scenario.max_user_cpu_hz)]),
        uav_serving=np.concatenate([plan.uav_serving, np.zeros(extra, dtype=bool)]),
    )


def perturbations(scenario, plan: Plan, scheme: str, rng: np.random.Generator):
    """Random variations of a plan: slower CPUs, lower or withheld powers, a late start. Each
    is finished by a local tail; the caller keeps those `evaluate` finds feasible."""
    n, k = plan.tx_power_w.shape
    serving = plan.uav_serving
    slower = plan.with_changes(cpu_hz=plan.cpu_hz * rng.uniform(0.2, 1.0, size=(n, k)))
    quieter = plan.with_changes(
        tx_power_w=plan.tx_power_w * np.where(rng.random(k) < 0.5, rng.uniform(0.3, 1.0), 1.0)
    )
    withheld = plan.with_changes(tx_power_w=plan.tx_power_w * (rng.random((n, 1)) < 0.8))
    wait = int(rng.integers(1, 6))
    late = Plan(
        positions_m=np.vstack([np.tile(plan.positions_m[0], (wait, 1)), plan.positions_m]),
        tx_power_w=np.vstack([np.zeros((wait, k)), plan.tx_power_w]),
        cpu_hz=np.vstack([np.full((wait, k), scenario.max_user_cpu_hz), plan.cpu_hz]),
        uav_serving=np.concatenate([np.full(wait, bool(serving[0])), serving]),
    )
    for variant in (slower, quieter, withheld, late):
        yield with_local_tail(scenario, variant, scheme)


def feasible_costs(scenario, scheme: str, rng: np.random.Generator) -> dict[str, float]:
    """Costs of every feasible plan the heuristics and their perturbations give."""
    plans = {"local": local_plan(scenario)}
    for name, make in (("fly_and_serve", fly_and_serve_plan), ("shared_hover", shared_hover_plan)):
        try:
            plans[name] = make(scenario, scheme)
        except InfeasiblePlanError as refused:  # its plan is infeasible, its variants may not be
            plans[name] = refused.plan
        except (NoFeasiblePlanError, PlanError):  # no plan of that heuristic at all
            continue
    for name in [name for name in plans if name != "local"]:
        for i, variant in enumerate(perturbations(scenario, plans[name], scheme, rng)):
            plans[f"{name}~{i}"] = variant
    costs = {}
    for name, plan in plans.items():
        result = evaluate(scenario, plan, scheme)
        if result.feasible:
            costs[name] = result.cost
    return costs


def assert_below(bound, costs: dict[str, float]) -> None:
    assert math.isfinite(bound.value) and bound.value >= 0.0
    assert bound.delay_part >= 0.0 and bound.energy_part >= 0.0
    assert bound.value == pytest.approx(bound.delay_part + bound.energy_part, rel=1e-12)
    beaten = {name: cost for name, cost in costs.items() if cost < bound.value}
    assert not beaten, f"bound {bound.value!r} above feasible plans {beaten}"


# --- (a) soundness -----------------------------------------------------------------------------
def _random_scenario(k, seed, nlos_over_los_db, **fields):
    """A random layout of K users in the defaults changed by `fields`; eta_NLoS is drawn as
    eta_LoS plus a margin, the order the scenario accepts (eta_LoS <= eta_NLoS)."""
    fields["nlos_excess_loss_db"] = fields["los_excess_loss_db"] + nlos_over_los_db
    return with_random_users(dataclasses.replace(Scenario(), **fields), seed, k)


scenarios = st.builds(
    _random_scenario,
    k=st.integers(1, 8),
    seed=st.integers(0, 10_000),
    task_bits=st.floats(2e6, 1.5e8),
    slot_s=st.floats(0.4, 1.0),
    bandwidth_hz=st.floats(0.5e6, 2e6),
    max_tx_power_w=st.floats(0.02, 0.3),
    max_user_cpu_hz=st.floats(5e7, 3e8),
    max_speed_mps=st.floats(5.0, 30.0),
    max_altitude_m=st.floats(100.0, 200.0),
    max_uav_cpu_hz=st.floats(2e9, 3e10),
    uav_energy_budget_j=st.floats(5e3, 3e4),
    jammer_power_w=st.floats(0.0, 0.6),
    eve_radius_m=st.floats(0.0, 40.0),
    min_eve_distance_m=st.floats(0.0, 30.0),
    min_secrecy_rate_bps=st.floats(0.0, 1.5e6),
    los_excess_loss_db=st.floats(0.0, 6.0),
    nlos_over_los_db=st.floats(0.0, 30.0),
    energy_weight=st.floats(0.0, 1.0),
)


@settings(
    max_examples=50,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(scenario=scenarios, max_examined=st.sampled_from([0, 3, 30, 400]))
def test_bound_below_every_feasible_plan(scenario, max_examined):
    """Property: finite, >= 0 and <= the cost of every feasible plan (heuristics, perturbed),
    for the exact bound (K <= 8 here) and the relaxed one alike, however many orders get their
    own bound before the rest are bounded by their chain sums (`max_examined`).

    A coarser grid than the default keeps the test fast; every grid gives a valid bound.
    """
    rng = np.random.default_rng(scenario.num_users)
    for scheme in SCHEMES:
        costs = feasible_costs(scenario, scheme, rng)
        for method in ("exact", "relaxed"):
            bound = lower_bound(
                scenario, scheme, cell_m=10.0, layer_m=5.0, method=method,
                max_examined=max_examined,
            )  # fmt: skip
            assert bound.method in (("orders", "chain") if method == "exact" else ("relaxed",))
            assert_below(bound, costs)


SCA_CASES = [
    dataclasses.replace(with_random_users(Scenario(), 11, 2), task_bits=3e7),
    dataclasses.replace(with_random_users(Scenario(), 23, 3), task_bits=2e7, energy_weight=0.8),
]


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("case", range(len(SCA_CASES)))
def test_bound_below_sca(case, scheme):
    """SCA/BCD's plan (and the heuristics') on fixed cases cost at least the default bound."""
    from solvers.sca import optimize

    scenario = SCA_CASES[case]
    bound = lower_bound(scenario, scheme)
    result = optimize(scenario, scheme)
    assert result.evaluation.feasible
    costs = feasible_costs(scenario, scheme, np.random.default_rng(case))
    costs["sca"] = result.cost
    assert_below(bound, costs)


def test_paper_scenario_bound_below_reference_costs(scenario):
    """The paper scenario: below the heuristics and the README's SCA/BCD costs, and tighter
    than the chain bound alone."""
    for scheme, sca_cost in (("noma", 14.02), ("tdma", 31.15)):
        bound = lower_bound(scenario, scheme)
        costs = feasible_costs(scenario, scheme, np.random.default_rng(0))
        costs["sca (reference)"] = sca_cost - 0.005
        assert_below(bound, costs)
        assert bound.method == "orders" and bound.delay_s >= bound.chain_delay_s
        assert bound.seconds < 30.0


def test_min_secrecy_rate_rules_users_out_of_cells(scenario):
    """Step A3': without the jammer E hears the users well, so in their 1/K TDMA shares most
    cells give a user less than R^sec_min; the bound counts no delivery there. It is then well
    above the bound that ignores R^sec_min (the same scenario with R^sec_min = 0, which admits
    more plans) and still below the scenario's feasible plans."""
    unjammed = dataclasses.replace(scenario, jammer_power_w=0.0)
    bound = lower_bound(unjammed, "tdma")
    ignoring = lower_bound(dataclasses.replace(unjammed, min_secrecy_rate_bps=0.0), "tdma")
    assert bound.value > 1.3 * ignoring.value
    assert_below(bound, feasible_costs(unjammed, "tdma", np.random.default_rng(0)))
    # NOMA, the jammer on: every useful cell clears R^sec_min; raising it can only raise the bound
    stricter = dataclasses.replace(
        scenario, min_secrecy_rate_bps=4.0 * scenario.min_secrecy_rate_bps
    )
    assert lower_bound(stricter, "noma").value >= lower_bound(scenario, "noma").value


def test_count_slots_by_hand():
    """Step A8': K L' <= l S + C min(M, S). 2 users of 100 bits, 10 local bits a user-slot,
    the UAV 40 a slot: with no endurance limit S >= 200 / 50 = 4; with M = 2 serving slots,
    S >= (200 - 80) / 10 = 12; nothing left, S = 0."""
    assert count_slots(2, 100.0, 10.0, 40.0, math.inf) == 4
    assert count_slots(2, 100.0, 10.0, 40.0, 2) == 12
    assert count_slots(2, 100.0, 10.0, 40.0, 4) == 4  # 4 slots: within the endurance
    assert count_slots(2, 0.0, 10.0, 40.0, 2) == 0
    assert count_slots(2, 100.0, 0.0, 40.0, 2) == math.inf  # no local computing, too few slots


@pytest.mark.parametrize("scheme", SCHEMES)
def test_a_huge_task_is_bounded_by_the_bits_counted(scheme):
    """At L = 1e9 bit most bits must be computed locally: A8' lifts the bound above what A7's
    chain gave (1472.6 in NOMA, 3471.4 in TDMA on the paper layout) and it stays below the
    all-local plan, the only feasible one of the heuristics there."""
    huge = dataclasses.replace(Scenario(), task_bits=1e9)
    bound = lower_bound(huge, scheme)
    counted = count_slots(
        huge.num_users, huge.task_bits - FINISHED_BELOW_BITS,
        local_bits(huge.max_user_cpu_hz, huge.slot_s, huge.user_cycles_per_bit),
        huge.max_uav_cpu_hz * huge.slot_s / huge.uav_cycles_per_bit, bound.serving_slots_max,
    )  # fmt: skip
    alpha = huge.delay_weight * huge.delay_unit_cost * huge.slot_s
    assert bound.value >= alpha * counted / huge.num_users * (1.0 - 1e-6)
    assert bound.value > {"noma": 1472.6, "tdma": 3471.4}[scheme] * 1.04
    assert bound.value <= evaluate(huge, local_plan(huge)).cost


# --- (b) a single user beside the UAV's start, by hand -----------------------------------------
def single_user_scenario(energy_weight: float) -> Scenario:
    """One user right below q_S(0) = (0, 250, 100) m; every other value the paper's."""
    return dataclasses.replace(
        Scenario(), num_users=1, users_xy_m=[(0.0, 250.0)], energy_weight=energy_weight
    )


def test_single_user_by_hand():
    """K = 1 at the defaults with w_1 = 0, so U_c = T_c; worked out on paper.

    UAV at q_S(0), 100 m straight above the user, elevation 90 deg:
      free space 20 log10(100) + 20 log10(4 pi 2e9 / c) = 40 + 38.4684 = 78.4684 dB;
      P_LoS = 1 / (1 + 12.08 exp(-0.11 (90 - 12.08))) = 0.997716;
      excess 0.997716 * 1.6 + 0.002284 * 23 = 1.6489 dB; L = 80.1173 dB; h = 9.7336e-9;
      SNR = 0.1 h / 1e-13 = 9733.6; R_S = 1e6 log2(9734.6) = 13.24891 Mbit/s.
    Nothing can do better: the gain falls with distance and is largest straight above at Z_min,
    where the UAV already is (no flight needed), and the user is alone (no interference).
    Eavesdropper, worst case over its disk (centre (290, 150), r_E = 25, z_E = 100):
      user to centre 306.757 m, nearest point 281.757 m: d = 298.977 m at 19.541 deg,
      L = 107.593 dB, h_E = 1.7404e-11; jammer (300, 250) to centre 100.499 m, farthest point
      125.499 m: d = 160.468 m at 38.549 deg, L = 92.662 dB, h_J = 5.4179e-10;
      SINR_E = 0.1 h_E / (0.2 h_J + 1e-13) = 0.016047; R_E = 1e6 log2(1.016047) = 22.97 kbit/s.
    Per slot (0.5 s): offloaded 0.5 (13.24891 - 0.02297) Mbit = 6.612971 Mbit, local
    0.5 * 1e8 / 1000 = 0.05 Mbit; together 6.662971 Mbit. The task is done once less than a
    bit is left: 99,999,999 bit / 6.662971 Mbit = 15.0083 slots, so 16 slots: T_c = 8.0 s and
    U_c = w_2 c_T T_c / K = 8.0. Hovering at q_S(0) at P_max and F_max reaches it exactly.
    """
    scenario = single_user_scenario(energy_weight=0.0)
    c = 299_792_458.0
    los = 1.0 / (1.0 + 12.08 * math.exp(-0.11 * (90.0 - 12.08)))
    loss_db = 20 * math.log10(100.0) + 20 * math.log10(4 * math.pi * 2e9 / c)
    loss_db += los * 1.6 + (1.0 - los) * 23.0
    assert_allclose(loss_db, 80.1173, atol=1e-4)
    assert_allclose(10 ** (-loss_db / 10), 9.7336e-9, rtol=1e-4)
    assert_allclose(ground_to_air_gain(0.0, 100.0, scenario), 9.7336e-9, rtol=1e-4)
    per_slot_bits = 0.5 * (13.24891e6 - 0.02297e6) + 0.05e6
    assert math.ceil((1e8 - 1.0) / per_slot_bits) == 16

    for scheme in SCHEMES:  # with one user TDMA's share is the whole slot
        bound = lower_bound(scenario, scheme)
        assert bound.value == pytest.approx(8.0, rel=1e-12)
        assert bound.delay_s == pytest.approx(8.0) and bound.energy_part == 0.0
        assert_allclose(bound.user_delay_s, [8.0])
        hover = Plan(
            positions_m=np.tile(scenario.uav_start, (17, 1)),
            tx_power_w=np.full((16, 1), scenario.max_tx_power_w),
            cpu_hz=np.full((16, 1), scenario.max_user_cpu_hz),
        )
        result = evaluate(scenario, hover, scheme)
        assert result.feasible and result.cost == pytest.approx(8.0, rel=1e-12)
        assert bound.value <= result.cost


def test_single_user_energy_priced():
    """K = 1 with w_1 = 0.5: the delay part is the 16 slots above (w_2 T_c = 4.0), the energy
    part is >= 0, and hovering at P_max and F_max costs 0.5 (8.0 + 16 (0.05 + 0.00005)) =
    4.4004: 0.1 W * 0.5 s transmitting and 0.5 s * 1e-28 * (1e8)^3 computing per slot."""
    scenario = single_user_scenario(energy_weight=0.5)
    bound = lower_bound(scenario, "noma")
    assert bound.delay_part == pytest.approx(4.0, rel=1e-12)
    hover = Plan(
        positions_m=np.tile(scenario.uav_start, (17, 1)),
        tx_power_w=np.full((16, 1), scenario.max_tx_power_w),
        cpu_hz=np.full((16, 1), scenario.max_user_cpu_hz),
    )
    result = evaluate(scenario, hover, "noma")
    assert result.feasible and result.cost == pytest.approx(4.4004, rel=1e-12)
    assert 4.0 <= bound.value <= result.cost


# --- (b') the relaxed bound, for any accepted K ------------------------------------------------
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k", [4, 6])
def test_relaxed_below_exact_on_the_same_grid(k, scheme):
    """Where both run, on one grid (cells coarse enough that the exact table is not coarsened),
    the relaxed bound keeps less of the argument than the exact one and so comes out no
    higher; its i-th completion bound (R3 part) starts from the same per-user makespans.
    Both are valid bounds, so this is the relaxation's expected order rather than a theorem;
    on these layouts the relaxed bound is 75-99% of the exact one."""
    for seed in range(3):
        scenario = with_random_users(Scenario(), seed, num_users=k)
        exact = lower_bound(scenario, scheme, cell_m=10.0, layer_m=5.0, method="exact")
        relaxed = lower_bound(scenario, scheme, cell_m=10.0, layer_m=5.0, method="relaxed")
        assert relaxed.details["cell_m"] == exact.details["cell_m"] == 10.0
        assert relaxed.cells == exact.cells
        assert 0.0 < relaxed.value <= exact.value
        assert relaxed.delay_s <= exact.delay_s and relaxed.energy_part == 0.0
        # Each user's makespan alone is the same quantity in both (A6, S = {k}); the exact
        # method's weights round differently, which may move a ceiling by a slot.
        assert_allclose(relaxed.user_delay_s, exact.user_delay_s, atol=scenario.slot_s)


def _plans_at_large_k(scenario, scheme):
    """Feasible plans of the fast heuristics (local, fly-and-serve and its perturbations)."""
    rng = np.random.default_rng(scenario.num_users)
    plans = {"local": local_plan(scenario)}
    try:
        plans["fly_and_serve"] = fly_and_serve_plan(scenario, scheme)
    except InfeasiblePlanError as refused:
        plans["fly_and_serve"] = refused.plan
    for i, variant in enumerate(perturbations(scenario, plans["fly_and_serve"], scheme, rng)):
        plans[f"fly_and_serve~{i}"] = variant
    results = {name: evaluate(scenario, plan, scheme) for name, plan in plans.items()}
    return {name: result.cost for name, result in results.items() if result.feasible}


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize(("k", "task_bits"), [(20, 2e7), (100, 4e6)])
def test_relaxed_below_feasible_plans_at_large_k(k, task_bits, scheme):
    """K = 20 and K = 100 (where the exact method refuses): the default method is the relaxed
    one, and it stays below every feasible plan of the heuristics. Tasks small enough that
    fly-and-serve finishes in NOMA at both sizes (and in TDMA at K = 100), so the bound meets
    a plan that offloads, not only the all-local one."""
    scenario = dataclasses.replace(
        with_random_users(Scenario(), 0, num_users=k), task_bits=task_bits
    )
    bound = lower_bound(scenario, scheme, cell_m=10.0, layer_m=5.0)
    assert bound.method == "relaxed" and bound.order == ()
    costs = _plans_at_large_k(scenario, scheme)
    assert "local" in costs
    if scheme == "noma" or k == 100:
        assert "fly_and_serve" in costs
    assert_below(bound, costs)
    # Every user waits at least its own least makespan (R3), so the sum does too.
    assert bound.delay_s >= bound.user_delay_s.sum() > 0.0


def test_relaxed_bound_grows_with_the_task():
    """A larger task can only need more slots: the relaxed bound is monotone in L."""
    scenario = with_random_users(Scenario(), 5, num_users=30)
    values = [
        lower_bound(
            dataclasses.replace(scenario, task_bits=task), "noma", cell_m=20.0, method="relaxed"
        ).value
        for task in (2e6, 8e6, 3.2e7)
    ]
    assert values[0] < values[1] < values[2]


def test_exact_refuses_beyond_its_limit():
    """Beyond EXACT_MAX_USERS the exact method names K and the limit instead of running out
    of memory (K = 22 used to end in numpy's _ArrayMemoryError)."""
    scenario = with_random_users(Scenario(), 0, num_users=EXACT_MAX_USERS + 1)
    with pytest.raises(
        ValueError,
        match=rf"method = 'exact' with num_users = {EXACT_MAX_USERS + 1} is not allowed; "
        rf"allowed: num_users in \[1, {EXACT_MAX_USERS}\]",
    ):
        lower_bound(scenario, "noma", method="exact")
    with pytest.raises(ValueError, match=r"method = 'dp' is not allowed; allowed: auto, exact"):
        lower_bound(scenario, "noma", method="dp")


# --- (b'') robustness: infinite gains -----------------------------------------------------------
def test_tiny_min_altitude_gives_a_finite_valid_bound():
    """Z_min = 1e-7 m: within the altitude tolerance the UAV may sit on a user at altitude 0,
    so a cell's gain ceiling is infinite (it was a NaN, `cannot convert float NaN to integer`).
    Only the UAV's CPU then caps that cell; the bound is finite, energy is not priced, and it
    stays below the heuristics' feasible plans."""
    scenario = dataclasses.replace(Scenario(), min_altitude_m=1e-7)
    touching = cell_gain_ceiling(
        scenario,
        scenario.users_xy[:1],
        [[*scenario.users_xy[0] - 1.0, 0.0]],
        [[*scenario.users_xy[0] + 1.0, 1.0]],
    )
    assert np.isinf(touching).all()
    for scheme in SCHEMES:
        costs = feasible_costs(scenario, scheme, np.random.default_rng(1))
        for method in ("exact", "relaxed"):
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # no inf - inf or 0 x inf on the way
                bound = lower_bound(scenario, scheme, cell_m=10.0, method=method)
            assert bound.energy_part == 0.0 and bound.insecure_users == ()
            assert_below(bound, costs)


def test_vertex_ceiling_with_an_infinite_snr():
    """Every set holding a user of infinite SNR is unbounded (the CPU caps it later); the
    others are what they are without that user, and nothing is a NaN."""
    snr = np.array([[np.inf, 50.0, 200.0]])
    eve = np.array([1e4, 2e4, 3e4])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bits = vertex_sum_ceiling_bits(snr, eve, 1e6, 0.5)[0]
    finite = vertex_sum_ceiling_bits(np.array([[0.0, 50.0, 200.0]]), eve, 1e6, 0.5)[0]
    with_first = np.arange(8) & 1 == 1
    assert np.isinf(bits[with_first]).all()
    assert_allclose(bits[~with_first], finite[~with_first], rtol=1e-15)
    assert (bits[~with_first][1:] > 0.0).all()


def eve_on_user_scenario() -> Scenario:
    """E at altitude 0 with user 1 inside its disk: E can sit on the user, h^ub_{1,E} = inf."""
    base = Scenario()
    users = ((290.0, 160.0), *(tuple(xy) for xy in base.users_xy[1:]))
    return dataclasses.replace(base, eve_altitude_m=0.0, users_xy_m=users)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_a_user_the_eavesdropper_can_sit_on_has_no_secure_rate(scheme):
    """User 1 never transmits securely: both methods say so, and its own least delay is that
    of local computing alone, ceil(L' / (delta F_max / C)) slots; the bound is finite and
    below the feasible plans (only all-local is one here)."""
    scenario = eve_on_user_scenario()
    assert np.isinf(eve_channels(scenario).user_gain_ub[0])
    local_slots = math.ceil(
        (scenario.task_bits - 1.0)
        / local_bits(scenario.max_user_cpu_hz, scenario.slot_s, scenario.user_cycles_per_bit)
    )
    costs = feasible_costs(scenario, scheme, np.random.default_rng(2))
    for method in ("exact", "relaxed"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            bound = lower_bound(scenario, scheme, cell_m=10.0, method=method)
        assert bound.insecure_users == (1,)
        assert bound.user_delay_s[0] == pytest.approx(scenario.slot_s * local_slots)
        assert (bound.user_delay_s[1:] < bound.user_delay_s[0] / 10).all()
        assert_below(bound, costs)


# --- (c) bad input -----------------------------------------------------------------------------
def test_fewer_orders_examined_give_a_lower_valid_bound():
    """Random layout 0, K = 6, TDMA: every order examined gives the most; stopping after a few
    (the rest bounded by the next chain sum) gives less, never more, and never below the chain
    bound; a negative budget is refused naming it."""
    six = with_random_users(Scenario(), 0, num_users=6)
    kwargs = {"cell_m": 10.0, "layer_m": 5.0}
    full = lower_bound(six, "tdma", **kwargs)
    few = lower_bound(six, "tdma", max_examined=5, **kwargs)
    none = lower_bound(six, "tdma", max_examined=0, **kwargs)
    assert full.details["orders_examined"] > 5 and few.details["orders_examined"] == 5
    assert none.value <= few.value < full.value
    assert none.delay_s >= none.chain_delay_s
    with pytest.raises(ValueError, match="max_examined = -1 is not allowed"):
        lower_bound(six, "tdma", max_examined=-1, **kwargs)


def test_unknown_scheme_is_refused(scenario):
    with pytest.raises(ValueError, match=r"scheme = 'fdma' is not allowed; allowed: noma, tdma"):
        lower_bound(scenario, "fdma")


@pytest.mark.parametrize("value", [0.0, -5.0, math.nan])
def test_bad_cell_size_is_refused(scenario, value):
    with pytest.raises(ValueError, match=r"cell_m = .* is not allowed; allowed: a number > 0"):
        lower_bound(scenario, "noma", cell_m=value)


# --- the pieces of the argument against the model ----------------------------------------------
def test_cell_gain_ceiling_above_the_gain_inside(scenario, rng):
    """Step A2: no point of a cell has a larger gain than the cell's ceiling, at the paper's
    excess losses and at a steeper pair (the ceiling takes the least excess at either end of
    the elevations)."""
    steep = dataclasses.replace(scenario, los_excess_loss_db=0.0, nlos_excess_loss_db=30.0)
    for model in (scenario, steep):
        low = rng.uniform([0, 0, 100], [480, 480, 140], size=(200, 3))
        high = low + rng.uniform([0, 0, 0], [20, 20, 10], size=(200, 3))
        ceiling = cell_gain_ceiling(model, model.users_xy, low, high)
        points = rng.uniform(low[:, None, :], high[:, None, :], size=(200, 50, 3))
        horizontal = np.hypot(
            points[..., None, 0] - model.users_xy[:, 0], points[..., None, 1] - model.users_xy[:, 1]
        )
        gain = ground_to_air_gain(horizontal, points[..., None, 2], model)
        assert (gain <= ceiling[:, None, :]).all()


def test_vertex_sum_ceiling_above_noma_rates(scenario, paper_positions, rng):
    """Step A4: at a position, the NOMA secrecy bits of any set of users, for random powers of
    everyone (the model's SIC order), stay below the vertex bound of that set."""
    k = scenario.num_users
    for _ in range(20):
        position = np.array([*rng.uniform(0.0, 500.0, size=2), rng.uniform(100.0, 150.0)])
        gain = gains_to_uav(scenario, paper_positions, position)
        p_max = np.full(k, scenario.max_tx_power_w)
        eve = slot_rates(scenario, paper_positions, gain, p_max, scheme="noma").at_eve_bps
        ceiling = vertex_sum_ceiling_bits(
            gain * scenario.max_tx_power_w / scenario.noise_at_uav_w,
            eve,
            scenario.bandwidth_hz,
            scenario.slot_s,
        )
        powers = rng.uniform(0.0, scenario.max_tx_power_w, size=(500, k))
        powers *= rng.random((500, k)) < 0.7
        secrecy = slot_rates(scenario, paper_positions, gain, powers, scheme="noma").secrecy_bps
        bits = secrecy * scenario.slot_s  # (500, K)
        masks = (np.arange(1 << k)[:, None] >> np.arange(k)) & 1
        assert (bits @ masks.T <= ceiling * (1 + 1e-12) + 1e-6).all()


def test_least_propulsion_power_is_a_lower_bound(scenario):
    """Step A5: below P_v at every speed in [0, V_max], and close to its least value."""
    least = least_propulsion_power_w(scenario)
    speeds = np.linspace(0.0, scenario.max_speed_mps, 100_001)
    powers = propulsion_power_w(speeds, scenario)
    assert least <= powers.min() and least > powers.min() - 0.1


def test_bound_parts_and_json(scenario):
    bound = lower_bound(with_random_users(scenario, 3, 3), "tdma")
    data = bound.to_dict()
    assert data["lower_bound"] == bound.value and data["scheme"] == "tdma"
    assert set(bound.arguments) == {"delay", "energy"}
    assert len(bound.user_delay_s) == 3 and bound.delay_s >= bound.user_delay_s.max()
    assert bound.delay_part == pytest.approx(
        scenario.delay_weight * scenario.delay_unit_cost * bound.delay_s / 3
    )


def test_bound_does_not_depend_on_layout_slack(scenario):
    """The unreachable part of a layout changes nothing: a wider area (the box spans the users
    and q_S(0) only) gives the same bound."""
    wide = dataclasses.replace(scenario, area_m=(900.0, 900.0))
    assert lower_bound(wide, "noma", cell_m=10.0).value == pytest.approx(
        lower_bound(scenario, "noma", cell_m=10.0).value
    )


def test_chain_bound_alone_is_valid(scenario):
    """With the orders switched off (as for large K) the chain bound is used, and is lower."""
    chain = lower_bound(scenario, "tdma", cell_m=10.0, max_orders=1)
    full = lower_bound(scenario, "tdma", cell_m=10.0)
    assert chain.method == "chain" and chain.energy_part == 0.0
    assert chain.value <= full.value
