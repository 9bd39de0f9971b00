"""Declared designs: written with their hash before a family's episodes, fixed once those exist, and the
roles and corrections Table 3 gives the declared contrasts (Holm against statsmodels)."""

from __future__ import annotations

import polars as pl
import pytest

from vlaprobe.online.design import DesignChangedError, design_record, write_design
from vlaprobe.reporting.tables import mark_design
from vlaprobe.storage import parquet
from vlaprobe.storage.identity import identity_metadata

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run

DESIGN = {
    "family": "fam",
    "primary": "value-random",
    "alternative": "two-sided",
    "secondary": ["value-greedy"],
    "tasks": ["t"],
    "strategies": ["greedy", "random", "value"],
    "servers": {"s1": 1},
    "episodes_per_server": 2,
    "K": 4,
    "h": 5,
}


def episodes(root, design):
    path = root / "online" / "fam" / "s1" / "t" / "value.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pl.DataFrame({"family": ["fam"], "episode_index": [0]}).to_arrow()
    parquet.write_table(table.replace_schema_metadata(identity_metadata({"design": design})), path)
    return path


def test_a_design_is_written_with_its_hash_and_fixed_once_its_episodes_exist(tmp_path):
    out = tmp_path / "online" / "fam" / "design.json"
    record = write_design(DESIGN, out)
    assert record == design_record(DESIGN) and out.exists() and len(record["design_sha"]) == 16
    episodes(tmp_path, record)
    assert write_design(DESIGN, out)["design_sha"] == record["design_sha"]  # the same design: rewritten
    noted = {**DESIGN, "chosen_by": "a screening of 100 units"}  # a note is not what is tested
    assert write_design(noted, out)["design_sha"] == record["design_sha"]
    changed = {**DESIGN, "primary": "value-greedy", "secondary": []}
    with pytest.raises(
        DesignChangedError,
        match=r"online family 'fam': its declared design changed after 1 .*primary: 'value-random' -> 'value-greedy'",
    ):
        write_design(changed, out)
    episodes(
        tmp_path, None
    )  # episodes run under no declared design: a design declared after them is refused too
    with pytest.raises(DesignChangedError, match="ran under no declared design"):
        write_design(DESIGN, out)


def test_declared_contrasts_get_their_roles_the_declared_test_and_holm():
    from statsmodels.stats.multitest import multipletests

    from vlaprobe.stats import mcnemar_exact

    rows = []
    for task in ("t", "all"):
        for a, b, wins, losses in (
            ("value", "random", 7, 2),
            ("value", "greedy", 5, 3),
            ("probe_only", "random", 4, 4),
        ):
            rows.append(
                {
                    "family": "fam",
                    "task": task,
                    "a": a,
                    "b": b,
                    "pairs": 20,
                    "a_only": wins,
                    "b_only": losses,
                    "mcnemar_p": mcnemar_exact(wins, losses),
                }
            )
    design = {**DESIGN, "alternative": "greater", "secondary": ["value-greedy", "probe_only-random"]}
    marked = mark_design(pl.DataFrame(rows), {"fam": design})
    got = {(r["task"], r["a"], r["b"]): r for r in marked.iter_rows(named=True)}
    primary = got[("t", "value", "random")]
    assert (primary["role"], primary["alternative"]) == ("primary", "greater")
    assert primary["p_declared"] < primary["mcnemar_p"] and primary["p_holm"] is None
    secondary = [got[("t", "value", "greedy")], got[("t", "probe_only", "random")]]
    assert all(r["role"] == "secondary" for r in secondary)
    expected = multipletests([r["p_declared"] for r in secondary], method="holm")[1]
    assert [r["p_holm"] for r in secondary] == pytest.approx(list(expected))
    undeclared = mark_design(pl.DataFrame(rows), {})
    assert (
        set(undeclared["role"]) == {"exploratory"} and undeclared["p_holm"].null_count() == undeclared.height
    )
