"""studies/paired.py: per-layout comparisons from a study's runs.csv (synthetic runs tables)."""

import math

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose
from scipy import stats

from studies.paired import (
    NOT_ENOUGH_RUNS,
    BootstrapSettings,
    format_paired,
    interquartile_mean,
    normalised_scores,
    normalised_summary,
    oriented_pairs,
    paired_comparison,
    paired_tables,
    performance_profile,
    probability_of_improvement,
    write_paired_tables,
)
from studies.tables import SUMMARY_METRICS, format_table, summarize_runs

FEW = BootstrapSettings(reps=2000)


def runs_table(rows) -> pd.DataFrame:
    """A runs.csv as a study writes it, from (method, scheme, layout, seed, cost[, feasible])."""
    records = []
    for row in rows:
        method, scheme, layout, seed, cost, *rest = row
        feasible = rest[0] if rest else True
        record = {"method": method, "scheme": scheme, "layout": layout, "seed": seed}
        record |= {metric: cost for metric in SUMMARY_METRICS}
        record |= {"cost": cost, "feasible": feasible, "violations_speed": 0, "no_plan": ""}
        records.append(record)
    return pd.DataFrame(records)


def separated(jitter: float = 0.0) -> pd.DataFrame:
    """A cheaper than B by 1.5 (plus `jitter` per seed) on every layout and seed; the layouts'
    costs differ by a factor of 10."""
    rows = []
    for layout, base in {"L0": 10.0, "L1": 25.0, "L2": 50.0, "L3": 100.0}.items():
        for seed in range(3):
            a = base * (1.0 + 0.002 * seed)  # seeds spread less than A and B differ
            rows.append(("A", "noma", layout, seed, a))
            rows.append(("B", "noma", layout, seed, a + 1.5 + jitter * (seed - 1)))
    return runs_table(rows)


def pair(paired: pd.DataFrame, first: str, second: str, scheme: str = "noma") -> pd.Series:
    rows = oriented_pairs(paired[paired["scheme"] == scheme], first)
    (index,) = np.flatnonzero(rows["method_b"] == second)
    return rows.iloc[index]


@pytest.mark.parametrize("resample", ["layouts", "runs"])
@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_paired_interval_excludes_zero_where_the_marginal_intervals_overlap(resample, jitter):
    runs = separated(jitter)
    summary = summarize_runs(runs).set_index("method")
    lows, highs = summary["cost_ci95_low"], summary["cost_ci95_high"]
    assert max(lows) < min(highs)  # the marginal t intervals overlap: "no difference"

    settings = BootstrapSettings(reps=2000, resample=resample)
    row = pair(paired_comparison(runs, settings), "A", "B")
    assert row["pairs"] == 12 and row["a_cheaper"] == 12 and row["layouts"] == 4
    assert row["mean_difference"] == pytest.approx(-1.5)
    assert row["mean_difference_ci95_high"] < 0.0
    # Paired within layout and seed: the interval spans the jitter only, not the layouts.
    assert row["mean_difference_ci95_low"] >= -1.5 - jitter - 1e-9
    assert row["mean_difference_ci95_high"] <= -1.5 + jitter + 1e-9
    assert row["probability_of_improvement"] == 1.0
    assert row["probability_of_improvement_ci95_low"] == 1.0
    assert row["interval_note"] == ""
    reversed_row = pair(paired_comparison(runs, settings), "B", "A")
    assert reversed_row["probability_of_improvement"] == 0.0 and reversed_row["b_cheaper"] == 12


def test_normalised_costs_remove_the_layouts_scale():
    tables = paired_tables(separated(), FEW)
    scores = tables.scores.set_index(["method", "layout", "seed"])
    assert scores.loc[("A", "L0", 0), "ratio_to_best"] == 1.0
    assert scores.loc[("B", "L3", 0), "ratio_to_best"] == pytest.approx(101.5 / 100.0)
    best = tables.normalised.set_index("method")
    assert best.loc["A", "wins"] == 4 and best.loc["B", "wins"] == 0  # one best run a layout
    assert best.loc["A", "ratio_mean_ci95_high"] < best.loc["B", "ratio_mean_ci95_low"]


def test_bootstrap_is_seeded_and_reproducible():
    runs = separated(jitter=0.3)
    first = paired_tables(runs, BootstrapSettings(reps=500, seed=3))
    again = paired_tables(runs, BootstrapSettings(reps=500, seed=3))
    other = paired_tables(runs, BootstrapSettings(reps=500, seed=4))
    pd.testing.assert_frame_equal(first.normalised, again.normalised)
    pd.testing.assert_frame_equal(first.paired, again.paired)
    column = "mean_difference_ci95_low"
    assert first.paired[column].iloc[0] != other.paired[column].iloc[0]
    assert first.paired["mean_difference"].equals(other.paired["mean_difference"])


def test_a_groups_interval_does_not_move_when_the_study_gains_a_method():
    runs = separated(jitter=0.3)
    more = pd.concat([runs, runs_table([("C", "noma", "L0", 0, 12.0)])], ignore_index=True)
    alone, joined = (pair(paired_comparison(r, FEW), "A", "B") for r in (runs, more))
    assert alone["mean_difference_ci95_low"] == joined["mean_difference_ci95_low"]


def test_one_layout_and_one_seed_say_not_enough_runs(tmp_path):
    runs = runs_table([("A", "noma", "paper", 0, 10.0), ("B", "noma", "paper", 0, 12.0)])
    tables = paired_tables(runs, FEW)
    row = tables.paired.iloc[0]
    assert row["interval_note"] == NOT_ENOUGH_RUNS
    assert row["mean_difference"] == -2.0 and math.isnan(row["mean_difference_ci95_low"])
    assert (tables.normalised["interval_note"] == NOT_ENOUGH_RUNS).all()
    assert tables.normalised["ratio_mean"].tolist() == [1.0, 1.2]
    assert NOT_ENOUGH_RUNS in format_paired(tables)
    # In the CSVs the bounds are empty and the note says why.
    write_paired_tables(tables, tmp_path)
    text = (tmp_path / "paired.csv").read_text()
    assert "nan" not in text.lower() and NOT_ENOUGH_RUNS in text
    written = pd.read_csv(tmp_path / "normalised.csv", keep_default_na=False)
    assert (written["ratio_mean_ci95_low"] == "").all()
    assert (written["interval_note"] == NOT_ENOUGH_RUNS).all()


def test_one_seed_per_layout_has_an_interval_only_when_layouts_are_resampled():
    rows = []
    for i, base in enumerate([10.0, 20.0, 50.0, 100.0]):
        rows += [("A", "noma", f"L{i}", 0, base), ("B", "noma", f"L{i}", 0, base + 1.0 + i)]
    runs = runs_table(rows)  # A - B: -1, -2, -3, -4
    by_layouts = paired_comparison(runs, BootstrapSettings(reps=2000, resample="layouts"))
    by_runs = paired_comparison(runs, BootstrapSettings(reps=2000, resample="runs"))
    row = by_layouts.iloc[0]
    assert row["interval_note"] == ""
    assert -4.0 <= row["mean_difference_ci95_low"] < -2.5 < row["mean_difference_ci95_high"] <= -1
    assert by_runs["interval_note"].iloc[0] == NOT_ENOUGH_RUNS
    assert math.isnan(by_runs["mean_difference_ci95_low"].iloc[0])


def test_an_infeasible_run_loses_to_a_feasible_one():
    runs = runs_table(
        [
            ("A", "noma", "L0", 0, 5.0, False),  # cheaper, but infeasible
            ("B", "noma", "L0", 0, 10.0, True),
            ("A", "noma", "L1", 0, 8.0, True),
            ("B", "noma", "L1", 0, 9.0, True),
            ("A", "noma", "L2", 0, 3.0, False),  # both infeasible: a tie
            ("B", "noma", "L2", 0, 4.0, False),
            ("A", "noma", "L3", 0, math.nan, False),  # no plan handed over
            ("B", "noma", "L3", 0, 20.0, True),
        ]
    )
    tables = paired_tables(runs, FEW)
    row = tables.paired.iloc[0]
    assert (row["a_cheaper"], row["b_cheaper"], row["ties"]) == (1, 2, 1)
    assert row["both_feasible_pairs"] == 1 and row["mean_difference"] == -1.0
    assert row["probability_of_improvement"] == pytest.approx((0 + 1 + 0.5 + 0) / 4)
    scores = tables.scores.set_index(["method", "layout"])
    assert scores.loc[("A", "L0"), "ratio_to_best"] == math.inf
    assert scores.loc[("B", "L0"), "ratio_to_best"] == 1.0 and scores.loc[("B", "L0"), "wins"]
    assert scores.loc[("A", "L2"), "ratio_to_best"] == math.inf  # no feasible run on L2
    normalised = tables.normalised.set_index("method")
    assert normalised.loc["A", "ratio_mean"] == math.inf
    assert "3 infeasible run(s) count as inf" in normalised.loc["A", "interval_note"]
    assert not scores.loc[("A", "L2"), "wins"] and not scores.loc[("B", "L2"), "wins"]
    profile = performance_profile(tables.scores, [1.0, 1e6]).set_index(["method", "tau"])
    assert profile.loc[("A", 1e6), "fraction"] == 0.25  # only its feasible L1 run counts


def test_two_infeasible_methods_tie_in_the_bootstrap_too():
    rows = [(m, "noma", f"L{i}", 0, 10.0 + i, False) for m in "AB" for i in range(3)]
    row = paired_comparison(runs_table(rows), FEW).iloc[0]
    assert row["ties"] == 3 and row["probability_of_improvement"] == 0.5
    assert row["probability_of_improvement_ci95_low"] == 0.5
    assert row["probability_of_improvement_ci95_high"] == 0.5


def test_scheme_less_methods_are_compared_in_every_scheme():
    runs = runs_table(
        [
            ("local", "none", "L0", 0, 500.0),
            ("A", "noma", "L0", 0, 20.0),
            ("A", "tdma", "L0", 0, 40.0),
            ("B", "tdma", "L0", 0, 30.0),
            ("local", "none", "L1", 0, 500.0),  # the only feasible run on L1
            ("A", "noma", "L1", 0, 20.0, False),
        ]
    )
    paired = paired_comparison(runs, FEW)
    pairs = set(paired[["scheme", "method_a", "method_b"]].itertuples(index=False, name=None))
    assert pairs == {("noma", "local", "A"), ("tdma", "local", "A"), ("tdma", "local", "B"),
                     ("tdma", "A", "B")}  # fmt: skip
    wins = normalised_scores(runs).set_index(["method", "scheme", "layout"])["wins"]
    assert wins[("A", "noma", "L0")] and wins[("B", "tdma", "L0")]
    wins = normalised_scores(runs).set_index(["method", "scheme", "layout"])["wins"]
    assert not wins[("A", "tdma", "L0")] and not wins[("local", "none", "L0")]
    assert wins[("local", "none", "L1")] and not wins[("A", "noma", "L1")]


@pytest.mark.parametrize(
    ("seeds_a", "seeds_b", "expected"),
    [
        ((0, 1, 2), (0,), [(0, 0), (1, 0), (2, 0)]),  # a seedless B against every seed of A
        ((0, 1), (1, 2), [(1, 1)]),  # several seeds each: the common ones
        ((3,), (5,), [(3, 5)]),
    ],
)
def test_runs_are_paired_by_seed_or_against_a_single_run(seeds_a, seeds_b, expected):
    rows = [("A", "noma", "L0", s, 10.0 + s) for s in seeds_a]
    rows += [("B", "noma", "L0", s, 20.0 + s) for s in seeds_b]
    row = paired_comparison(runs_table(rows), FEW).iloc[0]
    assert row["pairs"] == len(expected)
    differences = [(10.0 + a) - (20.0 + b) for a, b in expected]
    assert row["mean_difference"] == pytest.approx(np.mean(differences))


def test_iqm_and_probability_of_improvement_follow_rliable_formulas(rng):
    for size in (1, 3, 4, 5, 8, 13):
        values = rng.lognormal(size=size)
        assert_allclose(interquartile_mean(values)[0], stats.trim_mean(values, 0.25))
    padded = np.array([[1.0, 2.0, 3.0, 100.0, np.nan], [4.0, np.inf, 5.0, 6.0, 7.0]])
    assert_allclose(interquartile_mean(padded), [2.5, 6.0])
    # Ties count a half: 1<2, 1<3, 2=2, 2<3.
    assert probability_of_improvement([1.0, 2.0], [2.0, 3.0]) == pytest.approx(3.5 / 4)
    assert probability_of_improvement([np.inf], [np.inf]) == 0.5


def test_two_runs_give_the_exact_bootstrap_interval():
    # Ratios 1 and 3 on one layout: resampled means 1, 2, 3 with probabilities 1/4, 1/2, 1/4,
    # so the 2.5% and 97.5% percentiles are 1 and 3 (without replacement it would be [2, 2]).
    runs = runs_table([("A", "noma", "L0", 0, 10.0), ("A", "noma", "L0", 1, 30.0)])
    row = normalised_summary(normalised_scores(runs), FEW).iloc[0]
    assert (row["ratio_mean"], row["ratio_mean_ci95_low"], row["ratio_mean_ci95_high"]) == (
        2.0,
        1.0,
        3.0,
    )


def test_many_runs_give_the_normal_approximations_interval():
    # 40 seeds on one layout: the percentile interval of the mean is close to mean +- 1.96 s/n^.5.
    costs = 10.0 + np.linspace(0.0, 4.0, 40) ** 2
    runs = runs_table([("A", "noma", "L0", seed, cost) for seed, cost in enumerate(costs)])
    row = normalised_summary(normalised_scores(runs), BootstrapSettings(reps=20_000)).iloc[0]
    ratios = costs / costs.min()
    half = 1.96 * ratios.std(ddof=1) / np.sqrt(ratios.size)
    assert_allclose(row["ratio_mean_ci95_low"], ratios.mean() - half, rtol=0.01)
    assert_allclose(row["ratio_mean_ci95_high"], ratios.mean() + half, rtol=0.01)


def test_performance_profile_counts_runs_within_tau_of_the_best():
    runs = runs_table(
        [
            ("A", "noma", "L0", 0, 10.0),
            ("B", "noma", "L0", 0, 20.0),
            ("A", "noma", "L1", 0, 15.0),
            ("B", "noma", "L1", 0, 10.0, False),  # infeasible: never within tau
            ("C", "noma", "L1", 0, 10.0),
        ]
    )
    profile = performance_profile(normalised_scores(runs), [1.0, 1.5, 2.0, 100.0])
    fraction = profile.set_index(["method", "tau"])["fraction"]
    assert fraction["A"].tolist() == [0.5, 1.0, 1.0, 1.0]
    assert fraction["B"].tolist() == [0.0, 0.0, 0.5, 0.5]
    assert fraction["C"].tolist() == [1.0] * 4


def test_the_printed_table_adds_the_normalised_mean_and_wins():
    runs = separated()
    tables = paired_tables(runs, FEW)
    lines = format_table(summarize_runs(runs), tables.normalised).splitlines()
    assert lines[0].split()[-2:] == ["norm.", "wins"]
    assert lines[1].split()[-2:] == ["1", "4/12"] and lines[2].split()[-1] == "0/12"


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [("reps", 10, "reps = 10"), ("seed", -1, "seed = -1"), ("resample", "tasks", "allowed")],
)
def test_bad_bootstrap_settings_are_refused(field, value, words):
    with pytest.raises(ValueError, match=words):
        BootstrapSettings(**{field: value})


def test_a_runs_table_without_a_needed_column_is_refused():
    with pytest.raises(ValueError, match="no column feasible"):
        paired_comparison(separated().drop(columns="feasible"))
    with pytest.raises(ValueError, match="2 rows for method A"):
        paired_comparison(pd.concat([separated().iloc[:1]] * 2))
    with pytest.raises(ValueError, match="cost = 'cheap' in row 2 is not a number"):
        paired_comparison(separated().astype({"cost": object}).assign(cost=[1.0, "cheap"] * 12))


# --- the CLI ------------------------------------------------------------------------------------


@pytest.fixture
def study(tmp_path):
    folder = tmp_path / "study"
    folder.mkdir()
    runs = pd.concat(
        [separated(0.3), runs_table([("local", "none", f"L{i}", 0, 500.0) for i in range(4)])]
    )
    runs.to_csv(folder / "runs.csv", index=False)
    return folder


def test_study_profile_writes_csv_and_png(run, study):
    result = run("study", "profile", "--study", study)
    assert result.exit_code == 0, result.output
    profile = pd.read_csv(study / "profile.csv")
    assert list(profile.columns) == ["scheme", "method", "tau", "fraction"]
    assert set(profile["method"]) == {"A", "B", "local"} and profile["tau"].min() == 1.0
    for _, curve in profile.groupby("method"):
        assert np.all(np.diff(curve["fraction"]) >= 0.0)
    assert (study / "profile.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_study_tables_writes_beside_the_runs_or_into_out(run, study, tmp_path):
    result = run("study", "tables", "--study", study, "--reps", 200)
    assert result.exit_code == 0, result.output
    assert "norm." in result.output and "A vs B" in result.output
    for name in ("summary.csv", "normalised.csv", "paired.csv"):
        assert (study / name).exists()
    out = tmp_path / "elsewhere"
    assert run("study", "profile", "--study", study, "--out", out).exit_code == 0
    assert (out / "profile.csv").exists() and (out / "profile.png").exists()


def test_study_profile_refuses_a_directory_without_runs(run, tmp_path):
    result = run("study", "profile", "--study", tmp_path / "missing")
    assert result.exit_code == 1 and "holds no runs.csv" in result.output
    assert not (tmp_path / "missing").exists()
    (tmp_path / "broken").mkdir()
    separated().drop(columns="cost").to_csv(tmp_path / "broken" / "runs.csv", index=False)
    result = run("study", "tables", "--study", tmp_path / "broken")
    assert result.exit_code == 1 and "no column cost" in result.output
    (tmp_path / "file").write_text("")
    assert run("study", "profile", "--study", tmp_path / "file").exit_code == 2
    result = run("study", "tables", "--study", tmp_path / "broken", "--out", tmp_path / "file")
    assert result.exit_code == 2 and "is a file" in result.output


def test_compare_writes_paired_and_normalised_beside_the_summary(run, tmp_path):
    out = tmp_path / "compare"
    options = ["--preset", "quick", "--workers", 1, "--out", out]
    result = run("study", "compare", "--methods", "local,fly-and-serve", *options)
    assert result.exit_code == 0, result.output
    normalised = pd.read_csv(out / "normalised.csv")
    assert set(normalised["reference"]) == {"best", "bound"}  # runs.csv has the lower bound
    bound = normalised[normalised["reference"] == "bound"]
    assert (bound["ratio_mean"] >= 1.0).all()
    paired = pd.read_csv(out / "paired.csv")
    assert set(paired["scheme"]) == {"noma", "tdma"}
    assert "norm." in result.output and "wins" in result.output
