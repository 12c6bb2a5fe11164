"""studies/paired.py beyond tests/test_paired.py: refusals and edge cases that mutation testing
found unpinned (docs/mutation.md)."""

import math
import re
import warnings
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from studies.paired import (
    NOT_ENOUGH_RUNS,
    PAIRED_COLUMNS,
    BootstrapSettings,
    _generator,
    _percentile_interval,
    _quantile,
    _strata,
    check_runs,
    effective_cost,
    format_paired,
    interquartile_mean,
    normalised_scores,
    normalised_summary,
    oriented_pairs,
    paired_comparison,
    paired_tables,
    performance_profile,
    plot_profile,
    profile_taus,
    read_runs,
    run_profile,
    run_tables,
)
from studies.tables import SUMMARY_METRICS


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"reps": 99}, r"reps = 99 is not allowed: an integer >= 100"),
        ({"reps": 100.0}, r"reps = 100.0 is not allowed"),
        ({"seed": -1}, r"seed = -1 is not allowed: an integer >= 0"),
        ({"seed": 1.0}, r"seed = 1.0 is not allowed"),
        ({"resample": "tasks"}, r"resample = 'tasks' is not known; allowed: layouts, runs"),
    ],
)
def test_bad_bootstrap_settings_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        BootstrapSettings(**changes)


def test_the_least_bootstrap_settings_are_allowed():
    settings = BootstrapSettings(reps=100, seed=0, resample="runs")
    assert settings.columns() == {
        "bootstrap_resample": "runs",
        "bootstrap_reps": 100,
        "bootstrap_seed": 0,
    }


def test_an_infeasible_or_planless_run_costs_infinity():
    runs = pd.DataFrame({"cost": [3.0, 4.0, math.nan], "feasible": [True, False, True]})
    assert effective_cost(runs).tolist() == [3.0, math.inf, math.inf]
    assert effective_cost(runs).dtype == np.float64


# --- the tables of a study and their printed form -------------------------------------------
def _runs(rows) -> pd.DataFrame:
    """A runs table from (method, scheme, layout, seed, cost[, feasible])."""
    records = []
    for method, scheme, layout, seed, cost, *rest in rows:
        feasible = rest[0] if rest else True
        records.append(
            {"method": method, "scheme": scheme, "layout": layout, "seed": seed}
            | {"cost": cost, "feasible": feasible}
        )
    return pd.DataFrame(records)


def _spread(method, scheme, offset, jitter=0.0):
    """Three seeds on each of four layouts whose costs differ by a factor of 10."""
    rows = []
    for layout, base in {"L0": 10.0, "L1": 25.0, "L2": 50.0, "L3": 100.0}.items():
        for seed in range(3):
            rows.append((method, scheme, layout, seed, base + offset + jitter * seed))
    return rows


SETTINGS = BootstrapSettings(reps=200, seed=5)


def test_the_settings_given_draw_every_table():
    tables = paired_tables(
        _runs(_spread("A", "noma", 0.0) + _spread("B", "noma", 1.0, 0.3)), SETTINGS
    )
    for table in (tables.normalised, tables.paired):
        assert (table["bootstrap_reps"] == 200).all() and (table["bootstrap_seed"] == 5).all()


def test_the_summary_gives_the_iqm_of_each_groups_ratios():
    runs = _runs(_spread("A", "noma", 0.0, 0.5) + _spread("B", "noma", 2.0, 0.1))
    tables = paired_tables(runs, SETTINGS)
    for method, row in tables.normalised.set_index("method").iterrows():
        ratios = tables.scores.loc[tables.scores["method"] == method, "ratio_to_best"]
        assert row["ratio_iqm"] == pytest.approx(interquartile_mean(ratios.to_numpy())[0])
        assert row["ratio_iqm_ci95_low"] <= row["ratio_iqm"] <= row["ratio_iqm_ci95_high"]


def test_groups_with_the_same_ratios_draw_their_own_resamples():
    # The resamples are drawn from the seed and the group's name: two methods with equal
    # ratios get the same point estimates but not the same intervals.
    runs = _runs(_spread("A", "noma", 0.0, 0.7) + _spread("B", "noma", 0.0, 0.7))
    summary = normalised_summary(normalised_scores(runs), SETTINGS).set_index("method")
    a, b = summary.loc["A"], summary.loc["B"]
    assert a["ratio_mean"] == b["ratio_mean"] and a["ratio_iqm"] == b["ratio_iqm"]
    bounds = ["ratio_mean_ci95_low", "ratio_mean_ci95_high"]
    assert a[bounds].tolist() != b[bounds].tolist()


HEADER = (
    "paired (leader vs other, same layout and seed): cheaper k/n; mean difference leader - "
    "other over the pairs both feasible [95% bootstrap]; P(leader cheaper) [95% bootstrap]"
)


def test_the_printed_comparison_has_one_line_per_rival_of_each_schemes_leader():
    rows = _spread("A", "noma", 0.0)  # alone in NOMA: nothing to pair, no line
    rows += _spread("C", "tdma", 0.0, 0.2) + _spread("D", "tdma", 1.0)
    rows += [("E", "tdma", layout, 0, 1e3, False) for layout in ("L0", "L1", "L2", "L3")]
    tables = paired_tables(_runs(rows), SETTINGS)
    lines = format_paired(tables).split("\n")
    assert lines[0] == HEADER and len(lines) == 3  # C leads TDMA against D and E
    paired = tables.paired.set_index(["method_a", "method_b"])
    rival = paired.loc[("C", "D")]
    low, high = rival["mean_difference_ci95_low"], rival["mean_difference_ci95_high"]
    # C - D = -1 + 0.2 seed, seeds 0, 1, 2: a mean of -0.8; method names padded to 8.
    assert lines[1].startswith("tdma  C vs D        cheaper 12/12  diff     -0.8 ")
    assert f" [{low:.4g}, {high:.4g}]  P 1 [1, 1]" in lines[1] and lines[1].endswith("]")
    # E has one run a layout, paired with each of C's three, and none feasible: no mean
    # difference, and the note says why.
    note = paired.loc[("C", "E"), "interval_note"]
    assert note and lines[2].endswith(f"  ({note})")
    assert lines[2].startswith(
        "tdma  C vs E        cheaper 12/12  diff        -                    -  P 1"
    )


def test_a_scheme_leader_is_chosen_among_its_own_and_the_schemeless_methods():
    # A (NOMA) is the cheapest overall; TDMA's leader is still a TDMA or scheme-less method.
    rows = _spread("A", "noma", 0.0) + _spread("B", "noma", 5.0)
    rows += _spread("C", "tdma", 2.0) + _spread("D", "tdma", 3.0)
    lines = format_paired(paired_tables(_runs(rows), SETTINGS)).split("\n")
    assert [line.split()[:4] for line in lines[1:]] == [
        ["noma", "A", "vs", "B"],
        ["tdma", "C", "vs", "D"],
    ]


def _study(tmp_path):
    folder = tmp_path / "results" / "compare"
    folder.mkdir(parents=True)
    runs = _runs(_spread("A", "noma", 0.0, 0.2) + _spread("B", "noma", 1.0))
    runs = runs.assign(**{metric: runs["cost"] for metric in SUMMARY_METRICS})
    runs.assign(violations_speed=0, no_plan="").to_csv(folder / "runs.csv", index=False)
    return folder


def test_the_tables_of_the_default_study_go_where_asked(tmp_path, monkeypatch):
    study = _study(tmp_path)
    monkeypatch.chdir(tmp_path)
    said = []
    tables = run_tables(out_dir=tmp_path / "out", settings=SETTINGS, echo=said.append)
    out = tmp_path / "out"
    assert (tables.paired["bootstrap_reps"] == 200).all()
    assert (
        said[-1]
        == f"wrote {out / 'summary.csv'}, {out / 'normalised.csv'} and {out / 'paired.csv'}"
    )
    assert said[-2] == format_paired(tables)
    assert sorted(p.name for p in out.iterdir()) == ["normalised.csv", "paired.csv", "summary.csv"]
    assert [p.name for p in study.iterdir()] == ["runs.csv"]  # nothing beside the runs


def test_the_least_reps_refusal_says_why():
    with pytest.raises(ValueError, match=r"\(fewer resamples cannot place a 2\.5% percentile\)$"):
        BootstrapSettings(reps=10)


def test_the_percentile_interval_is_numpys_linear_quantile():
    values = np.random.default_rng(1).normal(size=41)
    expected = np.quantile(values, [0.025, 0.975])
    assert _percentile_interval(values) == pytest.approx(tuple(expected), rel=1e-12)


def test_a_groups_resamples_come_from_the_seed_and_its_names_crc32():
    # The stream is part of what makes recorded tables reproducible across versions.
    drawn = _generator(SETTINGS, "best", "A", "noma").integers(0, 1 << 30, size=4)
    expected = np.random.default_rng([5, zlib.crc32(b"best\x1fA\x1fnoma")]).integers(
        0, 1 << 30, size=4
    )
    assert drawn.tolist() == expected.tolist()


def test_the_bound_reference_summarises_the_ratio_to_each_runs_own_bound():
    runs = _runs(_spread("B", "noma", 2.0, 0.4) + _spread("A", "noma", 0.0, 0.4))
    runs["lower_bound"] = runs["cost"] / 1.25  # every run 25 % above its bound
    summary = normalised_summary(normalised_scores(runs), SETTINGS)
    assert summary[["method", "reference"]].values.tolist() == [
        ["B", "best"],
        ["A", "best"],
        ["B", "bound"],
        ["A", "bound"],
    ]  # in the order of runs.csv
    bound = summary[summary["reference"] == "bound"]
    assert bound["ratio_mean"].tolist() == pytest.approx([1.25, 1.25], rel=1e-12)
    assert (bound["layouts"] == 4).all() and (bound["runs"] == 12).all()
    assert (summary["interval_note"] == "").all()


def test_every_group_and_reference_draws_its_own_resamples():
    # The same ratios in four groups (two methods, two schemes, two references): four
    # different intervals, since the group's name (reference, method, scheme) seeds them.
    rows = _spread("A", "noma", 0.0, 0.7) + _spread("A", "tdma", 0.0, 0.7)
    rows += _spread("B", "noma", 0.0, 0.7)
    runs = _runs(rows)
    runs["lower_bound"] = runs.groupby("layout")["cost"].transform("min")
    summary = normalised_summary(normalised_scores(runs), SETTINGS)
    assert summary["ratio_mean"].nunique() == 1
    bounds = summary[["ratio_mean_ci95_low", "ratio_mean_ci95_high"]]
    assert len(bounds.drop_duplicates()) == len(summary) == 6


def test_the_summary_without_settings_uses_the_default_ones():
    summary = normalised_summary(normalised_scores(_runs(_spread("A", "noma", 0.0, 0.3))))
    assert summary["bootstrap_reps"].tolist() == [10_000]


def test_a_group_without_an_interval_and_with_infeasible_runs_says_both():
    runs = _runs([("A", "noma", "L0", 0, 5.0, False), ("B", "noma", "L0", 0, 4.0)])
    summary = normalised_summary(normalised_scores(runs), SETTINGS).set_index("method")
    assert (
        summary.loc["A", "interval_note"] == f"{NOT_ENOUGH_RUNS}; 1 infeasible run(s) count as inf"
    )
    assert summary.loc["B", "interval_note"] == NOT_ENOUGH_RUNS


def test_a_layout_with_fewer_runs_weighs_by_its_runs():
    # Runs resampled within their layouts: L0's three runs of ratio 1 and L1's one of ratio 2
    # always give the pooled mean 5/4, and A is always cheaper than B (padding left out).
    runs = _runs(
        [("A", "noma", "L0", s, 10.0) for s in range(3)]
        + [("A", "noma", "L1", 0, 20.0), ("B", "noma", "L1", 0, 10.0)]
        + [("B", "noma", "L0", s, 11.0) for s in range(3)]
    )
    settings = BootstrapSettings(reps=200, resample="runs")
    a = normalised_summary(normalised_scores(runs), settings).set_index("method").loc["A"]
    assert a["ratio_mean"] == a["ratio_mean_ci95_low"] == a["ratio_mean_ci95_high"] == 1.25
    row = paired_comparison(runs, settings).iloc[0]
    assert row["probability_of_improvement"] == 0.5  # cheaper on L0, dearer on L1
    assert row["probability_of_improvement_ci95_low"] == 0.5
    assert row["probability_of_improvement_ci95_high"] == 0.5


def test_the_padding_of_a_layout_with_fewer_runs_is_not_a_comparison():
    # A is always cheaper; L1 has one run each, padded to L0's three in the resamples.
    rows = [(m, "noma", "L0", s, c) for m, c in (("A", 1.0), ("B", 2.0)) for s in range(3)]
    rows += [("A", "noma", "L1", 0, 1.0), ("B", "noma", "L1", 0, 2.0)]
    row = paired_comparison(_runs(rows), BootstrapSettings(reps=200, resample="runs")).iloc[0]
    assert row["probability_of_improvement"] == 1.0
    assert row["probability_of_improvement_ci95_low"] == 1.0


def test_the_improvement_interval_spans_the_layouts_drawn():
    # One run each on two layouts, A cheaper on L0 only: a resample's P is the share of L0 in
    # its two draws, 0, 1/2 or 1 with chances 1/4, 1/2, 1/4, so the 95 % interval is [0, 1].
    runs = _runs(
        [("A", "noma", "L0", 0, 1.0), ("B", "noma", "L0", 0, 2.0)]
        + [("A", "noma", "L1", 0, 2.0), ("B", "noma", "L1", 0, 1.0)]
    )
    row = paired_comparison(runs, SETTINGS).iloc[0]
    assert row["probability_of_improvement"] == 0.5
    assert row["probability_of_improvement_ci95_low"] == 0.0
    assert row["probability_of_improvement_ci95_high"] == 1.0


def test_a_pair_turned_round_swaps_and_negates_everything():
    runs = _runs(_spread("A", "noma", 0.0, 0.3) + _spread("B", "noma", 1.0))
    runs.loc[(runs["method"] == "A") & (runs["layout"] == "L3"), "cost"] += 5.0  # B wins L3
    paired = paired_comparison(runs, SETTINGS)
    forward, (turned,) = paired.iloc[0], oriented_pairs(paired, "B").to_dict("records")
    assert list(oriented_pairs(paired, "B").columns) == list(paired.columns)
    assert (turned["method_a"], turned["method_b"]) == ("B", "A")
    assert (turned["a_cheaper"], turned["b_cheaper"]) == (
        forward["b_cheaper"],
        forward["a_cheaper"],
    )
    assert turned["a_cheaper_fraction"] == forward["b_cheaper"] / forward["pairs"] == 3 / 12
    assert turned["mean_difference"] == -forward["mean_difference"]
    assert turned["mean_difference_ci95_low"] == -forward["mean_difference_ci95_high"]
    assert turned["mean_difference_ci95_high"] == -forward["mean_difference_ci95_low"]
    p = "probability_of_improvement"
    assert turned[p] == 1.0 - forward[p]
    assert turned[f"{p}_ci95_low"] == 1.0 - forward[f"{p}_ci95_high"]
    assert turned[f"{p}_ci95_high"] == 1.0 - forward[f"{p}_ci95_low"]


# --- pairs without a layout, a seed or a feasible pair in common -----------------------------
NUMBERS = [c for c in PAIRED_COLUMNS if c.startswith(("mean_difference", "probability_of"))]


def test_methods_without_a_layout_in_common_give_an_empty_row():
    runs = _runs([("A", "noma", "L0", 0, 1.0), ("B", "noma", "L1", 0, 2.0)])
    paired = paired_comparison(runs, SETTINGS)
    (row,) = paired.to_dict("records")
    assert row["interval_note"] == "no layout in common: nothing to pair"
    assert (row["layouts"], row["pairs"], row["a_cheaper"], row["both_feasible_pairs"]) == (0,) * 4
    assert math.isnan(row["a_cheaper_fraction"])
    assert all(math.isnan(row[c]) for c in NUMBERS)
    assert (paired[NUMBERS + ["a_cheaper_fraction"]].dtypes == np.float64).all()


def test_runs_without_a_common_seed_say_so():
    runs = _runs([("A", "noma", "L0", s, 1.0) for s in (0, 1)])
    runs = pd.concat([runs, _runs([("B", "noma", "L0", s, 2.0) for s in (2, 3)])])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no mean of no pairs
        row = paired_comparison(runs, SETTINGS).iloc[0]
    assert (row["layouts"], row["pairs"]) == (1, 0) and math.isnan(row["a_cheaper_fraction"])
    assert row["interval_note"] == ("no runs to pair (no common seed): no wins or mean difference")
    assert row["probability_of_improvement"] == 1.0  # drawn per layout, not per pair


def test_a_lone_infeasible_pair_has_neither_a_mean_nor_an_interval():
    runs = _runs([("A", "noma", "L0", 0, 1.0, False), ("B", "noma", "L0", 0, 2.0)])
    paired = paired_comparison(runs, SETTINGS)
    row = paired.iloc[0]
    assert row["interval_note"] == (
        "no pair with both runs feasible: no mean difference; "
        f"probability of improvement: {NOT_ENOUGH_RUNS}"
    )
    assert row["probability_of_improvement"] == 0.0  # infeasible A loses
    assert (paired[NUMBERS].dtypes == np.float64).all()


def test_a_method_with_more_runs_on_a_layout_gives_an_interval():
    # One layout, three runs of A against a seedless B: the runs vary, so P has an interval.
    runs = _runs(
        [("A", "noma", "L0", s, 1.0 + s) for s in range(3)] + [("B", "noma", "L0", 0, 2.5)]
    )
    row = paired_comparison(runs, BootstrapSettings(reps=200, resample="runs")).iloc[0]
    assert row["probability_of_improvement"] == pytest.approx(2 / 3)
    assert row["probability_of_improvement_ci95_low"] < row["probability_of_improvement_ci95_high"]
    assert row["interval_note"] == ""
    assert row["a_cheaper_fraction"] == pytest.approx(2 / 3)  # 3.0 < 2.5 is not cheaper


def test_a_tie_is_not_cheaper():
    runs = _runs([("A", "noma", "L0", 0, 2.0), ("B", "noma", "L0", 0, 2.0)])
    row = paired_comparison(runs, SETTINGS).iloc[0]
    assert (row["a_cheaper"], row["ties"], row["a_cheaper_fraction"]) == (0, 1, 0.0)


def test_a_study_with_one_method_has_an_empty_paired_table_with_its_columns():
    paired = paired_comparison(_runs(_spread("A", "noma", 0.0)), SETTINGS)
    assert paired.empty and list(paired.columns) == PAIRED_COLUMNS


def test_the_paired_comparison_without_settings_uses_the_default_ones():
    runs = _runs([("A", "noma", f"L{i}", 0, 1.0 + i) for i in range(2)])
    runs = pd.concat([runs, _runs([("B", "noma", f"L{i}", 0, 3.0) for i in range(2)])])
    assert paired_comparison(runs)["bootstrap_reps"].tolist() == [10_000]


def test_improvement_pairs_the_same_layouts_whatever_order_the_runs_come_in():
    # B's runs list the layouts in the other order; on each layout A is cheaper on L0 only.
    rows = [("A", "noma", "L0", s, 1.0) for s in range(2)] + [("A", "noma", "L1", 0, 5.0)]
    rows += [("B", "noma", "L1", 0, 4.0)] + [("B", "noma", "L0", s, 2.0) for s in range(2)]
    row = paired_comparison(_runs(rows), BootstrapSettings(reps=200, resample="runs")).iloc[0]
    # Every resample keeps both layouts: P is 1 on L0 and 0 on L1 whatever is drawn.
    assert row["probability_of_improvement"] == 0.5
    assert row["probability_of_improvement_ci95_low"] == row["probability_of_improvement_ci95_high"]


# --- the bootstrap's pieces ---------------------------------------------------------------------
@pytest.mark.parametrize("size", [2, 3, 40, 41, 1001])
@pytest.mark.parametrize("q", [0.0, 0.025, 0.3, 0.975, 1.0])
def test_the_quantile_is_numpys_linear_one(size, q):
    ordered = np.sort(np.random.default_rng(size).normal(size=size))
    assert _quantile(ordered, q) == pytest.approx(np.quantile(ordered, q), rel=1e-12, abs=1e-15)


def test_a_quantile_towards_inf_is_inf_and_between_infs_too():
    assert _quantile(np.array([1.0, math.inf]), 0.5) == math.inf
    assert _quantile(np.array([1.0, math.inf, math.inf]), 0.75) == math.inf
    assert _quantile(np.array([1.0, 2.0, math.inf]), 0.25) == 1.5


def test_the_strata_follow_the_order_of_appearance_or_the_one_given():
    ordered, counts, offsets = _strata([1.0, 2.0, 3.0, 4.0], ["b", "a", "b", "c"])
    assert ordered.tolist() == [1.0, 3.0, 2.0, 4.0]
    assert counts.tolist() == [2, 1, 1] and offsets.tolist() == [0, 2, 3]
    ordered, counts, offsets = _strata([1.0, 2.0, 3.0], ["b", "a", "b"], categories=["a", "b"])
    assert ordered.tolist() == [2.0, 1.0, 3.0]
    assert counts.tolist() == [1, 2] and offsets.tolist() == [0, 1]


# --- normalised costs and profiles ------------------------------------------------------------
@pytest.mark.parametrize(("cost", "shown"), [(0.0, "0"), (-2.0, "-2")])
def test_a_layout_whose_best_cost_is_not_positive_is_refused(cost, shown):
    # L8's best cost 0.5 comes first and is a cost like any other.
    runs = _runs([("B", "noma", "L8", 0, 0.5)] + _spread("A", "noma", 0.0))
    runs = pd.concat([runs, _runs([("B", "noma", "L9", 0, cost)])], ignore_index=True)
    with pytest.raises(ValueError, match=rf"^best cost on layout L9 is {shown}: <= 0$"):
        normalised_scores(runs)


def test_the_best_cost_is_the_layouts_cheapest_feasible_run_without_warnings():
    runs = _runs([("A", "noma", "L0", 0, 4.0), ("B", "noma", "L0", 0, 3.0, False)])
    runs = pd.concat([runs, _runs([("A", "noma", "L1", 0, 2.0, False)])], ignore_index=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # inf / inf on L1, where no run is feasible
        scores = normalised_scores(runs)
    assert scores["best_cost"].dtype == np.float64
    assert scores["best_cost"].tolist()[:2] == [4.0, 4.0] and math.isnan(scores["best_cost"][2])
    assert scores["ratio_to_best"].tolist() == [1.0, math.inf, math.inf]


@pytest.mark.parametrize(
    ("bounds", "ratios"),
    [([0.5, 1.0], [4.0, 3.0]), ([0.0, 1.0], None), ([math.inf, 1.0], None), ([-1.0, 1.0], None)],
)
def test_a_ratio_to_the_bound_needs_every_bound_positive_and_finite(bounds, ratios):
    runs = _runs([("A", "noma", "L0", 0, 2.0), ("B", "noma", "L0", 0, 3.0)])
    scores = normalised_scores(runs.assign(lower_bound=bounds))
    assert ("ratio_to_bound" in scores) == (ratios is not None)
    if ratios is not None:
        assert scores["ratio_to_bound"].tolist() == ratios


def test_a_runs_table_refused_without_a_source_names_the_runs():
    runs = _runs(_spread("A", "noma", 0.0)).drop(columns="feasible")
    with pytest.raises(ValueError, match=r"^runs: no column feasible"):
        paired_comparison(runs)


def test_a_best_cost_below_one_is_a_cost_like_any_other():
    runs = _runs([("A", "noma", "L0", 0, 0.5), ("B", "noma", "L0", 0, 0.75)])
    assert normalised_scores(runs)["ratio_to_best"].tolist() == [1.0, 1.5]


def _scores(max_ratio):
    runs = _runs([("B", "noma", "L0", 0, 10.0 * max_ratio), ("A", "noma", "L0", 0, 10.0)])
    return normalised_scores(runs)


@pytest.mark.parametrize(("max_ratio", "tau_max"), [(3.0, 3.15), (1.5, 2.0)])
def test_the_profile_reaches_a_little_past_the_largest_ratio_or_two(max_ratio, tau_max):
    taus = profile_taus(_scores(max_ratio))
    assert len(taus) == 200 and taus[0] == 1.0 and taus[-1] == pytest.approx(tau_max)
    assert np.allclose(np.diff(np.log(taus)), np.log(tau_max) / 199)


def test_a_profile_of_only_infeasible_runs_reaches_two():
    runs = _runs([("A", "noma", "L0", 0, 10.0, False), ("B", "noma", "L0", 0, 9.0, False)])
    assert profile_taus(normalised_scores(runs))[-1] == 2.0


@pytest.mark.parametrize("tau_max", [1.0, 0.5, math.inf, math.nan])
def test_a_tau_max_that_is_not_above_one_is_refused(tau_max):
    with pytest.raises(ValueError, match=rf"^tau_max = {tau_max!r} is not allowed: a number > 1$"):
        profile_taus(_scores(3.0), tau_max)


def test_a_tau_max_just_above_one_is_allowed():
    assert profile_taus(_scores(3.0), 1.5, points=3).tolist() == pytest.approx([1.0, 1.5**0.5, 1.5])


def test_the_profile_lists_methods_in_the_order_of_the_runs():
    profile = performance_profile(_scores(3.0), [1, 2, 4])
    assert profile["tau"].dtype == np.float64  # thresholds given as integers too
    assert profile["method"].tolist() == ["B"] * 3 + ["A"] * 3
    assert profile["fraction"].tolist() == [0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
    assert profile.index.tolist() == list(range(6))


# --- the profile's figure -------------------------------------------------------------------------
@pytest.fixture
def drawn(monkeypatch):
    """The figures `plot_profile` hands to `save_figure`, instead of written."""
    import matplotlib.pyplot as plt

    import studies.figures

    figures = []
    monkeypatch.setattr(studies.figures, "save_figure", lambda f, path: figures.append((f, path)))
    yield figures
    for figure, _ in figures:
        plt.close(figure)


def _profile(methods_by_scheme, taus=(1.0, 2.0, 4.0)):
    tables = []
    for scheme, methods in methods_by_scheme.items():
        for i, method in enumerate(methods):
            fraction = np.linspace(0.1, 1.0, len(taus)) * (i + 1) / len(methods)
            tables.append(
                pd.DataFrame(
                    {"scheme": scheme, "method": method, "tau": taus, "fraction": fraction}
                )
            )
    return pd.concat(tables, ignore_index=True)


def test_the_profile_figure_has_one_panel_a_scheme_with_a_step_line_a_method(drawn, tmp_path):
    import matplotlib.pyplot as plt

    # 22 methods, listed against their sorted order, so that colours and styles wrap twice.
    methods = [f"m{i:02d}" for i in range(21, -1, -1)]
    profile = _profile({"noma": methods, "tdma": methods[:2]})
    plot_profile(profile, tmp_path / "p.png")
    ((figure, path),) = drawn
    assert path == tmp_path / "p.png"
    assert figure.get_size_inches().tolist() == pytest.approx([11.0, 4.2])
    axes = figure.get_axes()
    assert [a.get_subplotspec().get_geometry() for a in axes] == [(1, 2, 0, 0), (1, 2, 1, 1)]
    colours = plt.get_cmap("tab20").colors
    for axis, scheme, names in zip(axes, ["noma", "tdma"], [methods, methods[:2]], strict=True):
        assert axis.get_title() == scheme.upper() and axis.get_xscale() == "log"
        assert axis.get_xlabel() == "tau (cost / best feasible cost on the layout)"
        assert axis.get_ylabel() == "fraction of runs within tau of the best"
        assert axis.get_ylim() == pytest.approx((-0.02, 1.02))
        lines = axis.get_lines()
        assert [line.get_label() for line in lines] == names
        for i, line in enumerate(lines):
            assert line.get_drawstyle() == "steps-post"
            assert line.get_color() == colours[(2 * i) % 20 + (i // 10) % 2]
            assert line.get_linestyle() == ("-", "--")[i % 2]
            curve = profile[(profile["scheme"] == scheme) & (profile["method"] == names[i])]
            assert line.get_xdata().tolist() == curve["tau"].tolist()
            assert line.get_ydata().tolist() == curve["fraction"].tolist()
        legend = axis.get_legend()
        assert [t.get_text() for t in legend.get_texts()] == names
        assert legend._loc == 4 and legend.get_texts()[0].get_fontsize() == 7  # lower right
    # The colours of methods 10 and 11 are the odd entries of tab20, after the even ones.
    assert colours[(2 * 10) % 20 + 1] != colours[0]


def test_the_profile_panel_of_schemeless_methods_says_no_scheme(drawn, tmp_path):
    plot_profile(_profile({"none": ["local"]}), tmp_path / "p.png")
    ((figure, _),) = drawn
    (axis,) = figure.get_axes()
    assert axis.get_title() == "no scheme"
    assert figure.get_size_inches().tolist() == pytest.approx([5.5, 4.2])


def test_the_profile_of_the_default_study_goes_where_asked(tmp_path, monkeypatch, drawn):
    _study(tmp_path)
    monkeypatch.chdir(tmp_path)
    said = []
    profile = run_profile(out_dir="out", tau_max=8.0, echo=said.append)
    out = Path("out")
    assert said == [f"wrote {out / 'profile.csv'} and {out / 'profile.png'}"]
    assert profile["tau"].max() == pytest.approx(8.0)
    assert pd.read_csv(out / "profile.csv").shape == profile.shape
    assert [path for _, path in drawn] == [out / "profile.png"]


def test_a_study_without_runs_says_where_to_point(tmp_path):
    message = (
        f"{tmp_path / 'none'} holds no runs.csv: point --study at a finished study such as "
        "results/compare (`uavmec study compare` writes it)"
    )
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        read_runs(tmp_path / "none")


def test_an_unreadable_or_incomplete_runs_file_is_named(tmp_path):
    path = tmp_path / "runs.csv"
    path.write_bytes(b"\xff\xfe\x00broken")
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: cannot be read as a table"):
        read_runs(tmp_path)
    path.write_text("method,scheme\nA,noma\n")
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: no column layout, seed"):
        read_runs(tmp_path)


# --- the streams of the pair intervals -----------------------------------------------------------
def _one_run_a_layout():
    """A and B (and C, equal to B) with one run on each of 40 layouts, A cheaper on about half:
    enough layouts that the intervals depend on which ones each resample draws."""
    rng = np.random.default_rng(7)
    a, b = rng.uniform(1.0, 2.0, size=40), rng.uniform(1.0, 2.0, size=40)
    rows = [("A", "noma", f"L{i}", 0, cost) for i, cost in enumerate(a)]
    for method in ("B", "C"):
        rows += [(method, "noma", f"L{i}", 0, cost) for i, cost in enumerate(b)]
    return _runs(rows), a, b


def _layout_draws(name, layouts):
    """The layouts each resample draws from the stream `name` of the pair A, B in NOMA."""
    rng = _generator(SETTINGS, name, "noma", "A", "B")
    return rng, rng.integers(0, layouts, size=(SETTINGS.reps, layouts))


def test_the_difference_interval_resamples_layouts_from_the_pairs_own_stream():
    runs, a, b = _one_run_a_layout()
    row = pair_row(paired_comparison(runs, SETTINGS), "A", "B")
    _, drawn = _layout_draws("difference", len(a))
    means = (a - b)[drawn].mean(axis=1)
    low, high = np.quantile(means, [0.025, 0.975])
    assert row["mean_difference_ci95_low"] == pytest.approx(low, rel=1e-12)
    assert row["mean_difference_ci95_high"] == pytest.approx(high, rel=1e-12)


def test_the_improvement_interval_resamples_layouts_from_the_pairs_own_stream():
    # Several seeds: an interval of a probability over 40 layouts takes few values, which
    # another stream could give too.
    runs, a, b = _one_run_a_layout()
    for seed in range(8):
        settings = BootstrapSettings(reps=200, seed=seed)
        row = pair_row(paired_comparison(runs, settings), "A", "B")
        rng = _generator(settings, "improvement", "noma", "A", "B")
        drawn = rng.integers(0, len(a), size=(settings.reps, len(a)))
        wins = ((a < b) + 0.5 * (a == b))[drawn].mean(axis=1)
        low, high = np.quantile(wins, [0.025, 0.975])
        assert row["probability_of_improvement_ci95_low"] == pytest.approx(low, abs=1e-12)
        assert row["probability_of_improvement_ci95_high"] == pytest.approx(high, abs=1e-12)


def test_two_pairs_with_the_same_costs_draw_their_own_resamples():
    runs, _, _ = _one_run_a_layout()
    paired = paired_comparison(runs, SETTINGS)
    ab, ac = pair_row(paired, "A", "B"), pair_row(paired, "A", "C")
    assert ab["mean_difference"] == ac["mean_difference"]
    bounds = ["mean_difference_ci95_low", "mean_difference_ci95_high"]
    assert ab[bounds].tolist() != ac[bounds].tolist()


def pair_row(paired, first, second):
    (row,) = paired[(paired["method_a"] == first) & (paired["method_b"] == second)].to_dict(
        "records"
    )
    return pd.Series(row)


# --- the checks of a runs table ------------------------------------------------------------------
def test_check_runs_converts_costs_feasibility_and_layouts_and_renumbers_rows():
    runs = pd.DataFrame(
        {
            "method": ["A", "B"],
            "scheme": ["noma", "noma"],
            "layout": [3, 4],  # a layout number, read from CSV as an integer
            "seed": [0, 0],
            "cost": ["2.5", None],  # text, and a run without a plan
            "feasible": [True, math.nan],  # not written: infeasible
        },
        index=[5, 7],
    )
    checked = check_runs(runs)
    assert list(checked.columns) == list(runs.columns) and checked.index.tolist() == [0, 1]
    assert checked["cost"].dtype == np.float64 and checked["cost"].tolist()[0] == 2.5
    assert checked["feasible"].dtype == bool and checked["feasible"].tolist() == [True, False]
    assert checked["layout"].tolist() == ["3", "4"]
    # A feasible column left empty in every row is read as floats: NaN, infeasible.
    checked = check_runs(runs.assign(feasible=[math.nan, math.nan]))
    assert checked["feasible"].tolist() == [False, False]


def test_a_refused_runs_table_says_what_a_runs_table_needs():
    with pytest.raises(ValueError) as error:
        check_runs(pd.DataFrame({"method": ["A"]}), "x.csv")
    assert str(error.value) == (
        "x.csv: no column scheme, layout, seed, cost, feasible; a study's runs.csv has "
        "method, scheme, layout, seed, cost, feasible"
    )
    runs = _runs([("A", "noma", "L0", 0, 1.0)]).astype({"cost": object}).assign(cost=["cheap"])
    with pytest.raises(ValueError) as error:
        check_runs(runs, "x.csv")
    assert str(error.value) == (
        "x.csv: cost = 'cheap' in row 1 is not a number (an empty cost is a run without a plan)"
    )


def test_a_repeated_run_is_refused_naming_the_first_repeated_one():
    # The same method, scheme, layout and seed twice, with different costs.
    runs = _runs([("A", "noma", "L0", 0, 1.0), ("A", "noma", "L0", 0, 2.0)])
    with pytest.raises(ValueError, match=r"^runs: 2 rows for method A, scheme noma, layout L0, "):
        check_runs(runs)
    # Two runs repeated: the count is of the first one's rows (it said 3 before the fix).
    runs = _runs([("B", "noma", "L0", 0, 1.0), ("A", "noma", "L0", 0, 1.0)] * 2)
    with pytest.raises(
        ValueError, match=r"^runs: 2 rows for method B, scheme noma, layout L0, seed 0: one run"
    ):
        check_runs(runs)


def test_an_empty_runs_table_is_refused():
    with pytest.raises(ValueError, match=r"^x.csv: no runs: nothing to compare$"):
        check_runs(_runs([("A", "noma", "L0", 0, 1.0)]).iloc[:0], "x.csv")
