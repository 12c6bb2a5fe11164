"""The generated blocks of the results pages and the README (`docs/make_results.py`).

Each block is exactly what the script makes from the committed CSVs, so a page that disagrees
with its data (a stale page, or a CSV edited without rerunning the script) fails here; the
README's headline table is one of the blocks and says on what machine and budget the learners'
rows were made. The same holds for the inline values of the pages' sentences
(``<!-- value: NAME -->...<!-- end value -->``, from docs/data/claims.csv). The numbers of the
deterministic methods in those CSVs are recomputed from the library by
tests/test_readme_claims.py; the CSVs' own consistency (a mean inside its interval, "x best" the
ratio to the best all-feasible row) is checked here.
"""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "docs" / "make_results.py"


def _load():
    spec = importlib.util.spec_from_file_location("make_results", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_results = _load()
COMPARES = ("compare-default", "compare-from-scratch")
MARK = "<!-- generated: {} (python docs/make_results.py) -->"


def block(text: str, name: str) -> str:
    """The text between block `name`'s markers in `text`."""
    begin = MARK.format(name) + "\n"
    start = text.index(begin) + len(begin)
    return text[start : text.index(make_results.END, start)]


def test_every_generated_block_is_what_the_script_makes_from_the_data():
    assert make_results.run(check=True) == []


def test_check_exits_0_on_the_committed_pages():
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--check"], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_a_stale_block_is_found_and_rewritten():
    page = (ROOT / "docs" / "bound.md").read_text(encoding="utf-8")
    inside = block(page, "bound-paper")
    stale = page.replace(inside, inside.replace("12.952", "12.953"), 1)
    assert stale != page
    rewritten, found, names = make_results.rewrite(stale)
    assert "bound-paper" in found and names == ["bound-paper"]
    assert rewritten == page  # only the block changes, and back to what the data says
    assert make_results.rewrite(page)[2] == []


def test_text_outside_the_blocks_is_left_alone():
    page = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    reworded = page.replace("## How to read a table", "## Reading a table", 1)
    assert make_results.rewrite(reworded) == (
        reworded,
        ["compare-default", "compare-from-scratch"],
        [],
    )


@pytest.mark.parametrize(
    ("page_name", "name", "value", "stale_value"),
    [
        # a claim of docs/data/claims.csv
        ("bound.md", "bound-noma-order", "1, 3, 2, 5, 4", "3, 1, 2, 5, 4"),
        # a value of `make_results.DERIVED`, read from its data file
        ("drl.md", "polished-noma-seed2-cost", "14.94", "14.95"),
    ],
)
def test_a_stale_inline_value_is_found_and_rewritten(page_name, name, value, stale_value):
    page = (ROOT / "docs" / page_name).read_text(encoding="utf-8")
    marked = f"<!-- value: {name} -->{value}<!-- end value -->"
    assert page.count(marked) == 1
    stale = page.replace(marked, marked.replace(value, stale_value))
    rewritten, found, names = make_results.rewrite_values(stale)
    assert name in found and names == [name]
    assert rewritten == page  # only the value changes, and back to what its data says
    assert make_results.rewrite_values(page)[2] == []


def test_a_sentence_reworded_around_its_values_is_left_alone():
    page = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    reworded = page.replace("Flight endurance is", "The UAV's endurance is", 1)
    assert reworded != page
    new, found, stale = make_results.rewrite_values(reworded)
    assert new == reworded and stale == [] and "hover-endurance" in found


def test_every_claim_is_shown_on_the_pages_its_row_names():
    """Each row of docs/data/claims.csv: a value as printed, a kind, and pages that show it."""
    rows = make_results.claims()
    assert rows and all(row["value"] and row["page"] for row in rows.values())
    for name, row in rows.items():
        for page in row["page"].split():
            text = (ROOT / page).read_text(encoding="utf-8")
            assert f"<!-- value: {name} -->{row['value']}<!-- end value -->" in text, (name, page)


def test_a_claim_on_other_pages_than_its_row_says_is_refused(monkeypatch):
    rows = make_results.claims()
    rows["local-cost"] = {**rows["local-cost"], "page": "docs/scenarios.md"}
    monkeypatch.setattr(make_results, "claims", lambda: rows)
    with pytest.raises(make_results.BlockError, match="'local-cost' is on"):
        make_results.run(check=True)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("<!-- value: nonesuch -->1<!-- end value -->", "unknown inline value"),
        ("<!-- value: local-cost -->500.05\n<!-- end value -->", "no '<!-- end value -->'"),
    ],
)
def test_broken_inline_values_are_refused(text, message):
    with pytest.raises(make_results.BlockError, match=message):
        make_results.rewrite_values(text)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "<!-- generated: nonesuch (python docs/make_results.py) -->\n<!-- end generated -->",
            "unknown",
        ),
        ("<!-- generated: headline (python docs/make_results.py) -->\nno end", "no"),
    ],
)
def test_broken_markers_are_refused(text, message):
    with pytest.raises(make_results.BlockError, match=message):
        make_results.rewrite(text)


def test_the_readme_headline_table_is_generated_and_says_machine_and_budget():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    headline = block(readme, "headline")
    assert headline == block(
        (ROOT / "docs" / "results.md").read_text(encoding="utf-8"), "compare-default"
    )
    assert "```\nmethod " in headline and "docs/data/compare-default.csv" in headline
    flat = " ".join(headline.split())
    assert "recorded on the 2-core development machine" in flat
    assert "`ddpg-shipped`, `ddpg-paper-shipped`: DDPG policies" in flat
    assert "1000 episodes" in flat


def test_the_learners_trained_in_their_cell_are_labelled_not_reproducible():
    rows = make_results.read_rows(make_results.DATA / "compare-from-scratch.csv")
    in_cell = [row["method"] for row in rows if row["made"] == "in-cell"]
    assert in_cell == [
        "ddpg",
        "ddpg",
        "ddpg+sca",
        "ddpg+sca",
        "td3",
        "td3",
        "sac",
        "sac",
        "ppo",
        "ppo",
    ]
    results = block(
        (ROOT / "docs" / "results.md").read_text(encoding="utf-8"), "compare-from-scratch"
    )
    flat = " ".join(results.split())
    assert "`ddpg`, `ddpg+sca`, `td3`, `sac`, `ppo`: **trained inside the cell**" in flat
    assert "**not reproducible across CPUs**" in flat and "30 episodes" in flat


@pytest.mark.parametrize("name", COMPARES)
def test_the_compare_data_is_consistent(name):
    """What one row of a compare CSV implies about itself and the others, at the digits it was
    recorded with."""
    rows = make_results.read_rows(make_results.DATA / f"{name}.csv")
    assert {row["made"] for row in rows} <= set(make_results.MADE)
    feasible = [row for row in rows if row["feasible_runs"] == row["runs"]]
    best = min(float(row["cost_mean"]) for row in feasible)
    for row in rows:
        runs, fine, wins = int(row["runs"]), int(row["feasible_runs"]), int(row["wins"])
        assert 0 <= fine <= runs and 0 <= wins <= runs, row
        low, mean, high = (
            float(row[key]) for key in ("cost_ci95_low", "cost_mean", "cost_ci95_high")
        )
        assert low <= mean <= high, row
        # "x best" is printed to 3 significant digits, the costs to 4: within 1.5 half units
        ratio = float(row["cost_ratio_to_best"])
        half_unit = 0.5 * 10.0 ** (math.floor(math.log10(ratio)) - 2)
        assert abs(ratio - mean / best) <= 1.5 * half_unit, row
        assert (row["gap_to_bound_pct"] == "") == (fine == 0), row  # a gap needs a feasible run
        assert math.isinf(float(row["norm_ratio_mean"])) == (fine < runs), row


def test_the_generalise_table_reads_the_study_csv():
    page = (ROOT / "docs" / "general.md").read_text(encoding="utf-8")
    assert "`runs/general/generalise.csv`" in block(page, "generalise")
    rows = make_results.read_rows(make_results.GENERALISE)
    shown = [row for row in rows if row["method"] != "sca"]
    assert len(block(page, "generalise").strip().splitlines()) == 2 + 2 + len(shown)


def test_every_derived_value_is_named_once_and_shown():
    values = make_results.inline_values()
    assert not set(make_results.DERIVED) & set(make_results.claims())
    pages = "".join(page.read_text(encoding="utf-8") for page in make_results.PAGES)
    for name in make_results.DERIVED:
        assert f"<!-- value: {name} -->{values[name]['value']}<!-- end value -->" in pages, name


def test_the_shaped_table_reads_the_runs():
    page = (ROOT / "docs" / "drl.md").read_text(encoding="utf-8")
    shaped = block(page, "ddpg-shaped")
    assert "`runs/shaped/*/greedy.csv`" in shaped and "ddpg-shaped-polished.csv" in shaped
    assert "| NOMA seed 0 | 19.58 (240, 116) | 105.21 | 19.02 | 22.14 / 26.86 |" in shaped


def test_the_benchmark_values_are_read_from_its_output(tmp_path, monkeypatch):
    """The latest DDPG benchmark's numbers (docs/drl.md, general.md, benchmarks.md) follow
    runs/bench_ddpg.txt: a changed line there changes the value, and nothing else."""
    text = make_results.BENCH_DDPG.read_text(encoding="utf-8")
    assert make_results.DERIVED["bench-uavmec-steps"]() in text
    assert make_results.DERIVED["bench-16-uavmec-steps"]().replace(" ", "") in text
    changed = text.replace(
        "uavmec DDPG                                 108.0", "uavmec DDPG  109.5"
    )
    assert changed != text
    bench = tmp_path / "bench_ddpg.txt"
    bench.write_text(changed, encoding="utf-8")
    monkeypatch.setattr(make_results, "BENCH_DDPG", bench)
    assert make_results.DERIVED["bench-uavmec-steps"]() == "109.5"
    assert make_results.DERIVED["bench-sb3-steps"]() == "70.5"


def test_the_shielded_runs_sentence_names_the_outlier():
    """docs/drl.md's "Which policy a run hands over": the last policies and the best
    checkpoints' gains of runs/summary.csv, NOMA seed 2 (its long local tail) apart."""
    derived = make_results.DERIVED
    summary = make_results.read_rows(make_results.SUMMARY)
    costs = [float(row["cost"]) for row in summary if row["shield"] == "safe"]
    low, high = (float(end) for end in derived["shielded-last-costs"]().split("-"))
    assert round(max(costs), 2) == float(derived["ddpg-noma-seed2-last-cost"]()) > high
    assert low == round(min(costs), 2)
    assert float(derived["shielded-noma-seed2-best-gain"]()) > 100.0
