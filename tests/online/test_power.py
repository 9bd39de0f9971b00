"""The power table: discordance from paired screening units, the exact power of the design a family plans,
its minimal detectable effect and the units an effect needs (the exact computation is tested against a
simulation and a case by hand in tests/test_stats.py)."""

from __future__ import annotations

import polars as pl
import pytest

from vlaprobe.online.power import discordance, power_row, power_table, units_for
from vlaprobe.stats import mcnemar_power

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run


def screening(outcomes: dict[str, list[tuple[int, int]]]) -> pl.DataFrame:
    """Regime-style rows from (greedy, random) outcome pairs per task."""
    rows = []
    for task, pairs in outcomes.items():
        for i, (g, r) in enumerate(pairs):
            rows += [
                {"task": task, "episode_index": i, "strategy": "greedy", "success": bool(g)},
                {"task": task, "episode_index": i, "strategy": "random", "success": bool(r)},
            ]
    return pl.DataFrame(rows)


def test_discordance_counts_the_units_where_the_arms_differ():
    seen = discordance(screening({"a": [(1, 1), (1, 0), (0, 1), (0, 0)], "b": [(1, 0), (1, 1)]}))
    got = {r["task"]: (r["screened"], r["discordant"], r["discordance"]) for r in seen.iter_rows(named=True)}
    assert got == {"all": (6, 3, 0.5), "a": (4, 2, 0.5), "b": (2, 1, 0.5)}
    with pytest.raises(ValueError, match="needs paired 'greedy' and 'random'"):
        discordance(screening({"a": [(1, 1)]}).filter(pl.col("strategy") == "greedy"))


def test_the_power_row_is_the_exact_power_and_refuses_effects_beyond_the_discordance():
    row = power_row(60, 0.3)
    assert row["power_10"] == pytest.approx(mcnemar_power(60, 0.2, 0.1))
    assert row["power_5"] < row["power_10"] < row["power_15"] < row["power_20"]
    assert power_row(60, 0.12)["power_15"] is None and power_row(60, 0.12)["power_20"] is None
    assert 0 < row["mde_80"] <= 30
    n = row["units_for_10"]
    assert mcnemar_power(n, 0.2, 0.1) >= 0.8 > mcnemar_power(n // 2, 0.2, 0.1)
    assert units_for(0.10, 0.05) is None  # an effect larger than the discordance cannot happen


def test_the_table_plans_each_familys_units_and_pools_its_tasks():
    rows = screening({"a": [(1, 0), (0, 0), (1, 1), (0, 1)] * 5, "b": [(0, 0), (1, 0)] * 10})
    table = power_table(rows.with_columns(pl.lit("fam").alias("family")), {"fam": 6})
    assert table.columns[:5] == ["family", "task", "units", "screened", "discordance"]
    by_task = {r["task"]: r for r in table.iter_rows(named=True)}
    assert by_task["all"]["units"] == 12 and by_task["a"]["units"] == 6 and by_task["a"]["screened"] == 20
    assert by_task["a"]["mde_80"] is None  # 6 units: nothing within the discordance reaches 80%
    assert power_table(rows.with_columns(pl.lit("other").alias("family")), {"fam": 6}).height == 0
