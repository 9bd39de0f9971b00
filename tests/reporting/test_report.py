"""The report: plots drawn from the run's tables, the Markdown/HTML summary, `snakemake --report`."""

from __future__ import annotations

import base64
import io
import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import polars as pl
import pytest
from smk import smk

from vlaprobe.reporting.plots import layers_figure, plot_data, representation_figure, save_plot
from vlaprobe.reporting.tables import read_metrics

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run


def svg_texts(path_or_bytes) -> list[str]:
    src = io.BytesIO(path_or_bytes) if isinstance(path_or_bytes, bytes) else path_or_bytes
    return [t.text or "" for t in ET.parse(src).getroot().iter("{http://www.w3.org/2000/svg}text")]


@pytest.mark.workflow  # reads the tiny DAG's run
def test_plots_carry_the_numbers_of_their_tables(tiny_run):
    res = tiny_run / "results"
    rep = pl.read_csv(res / "tables" / "representation.csv")
    drawn = plot_data(res / "plots" / "representation.svg")
    row = rep.filter(pl.col("family") == "proprio").row(0, named=True)
    bar = drawn.filter((pl.col("family") == "proprio") & (pl.col("split") == "demo")).row(0, named=True)
    assert bar["r2"] == pytest.approx(row["demo_r2"], abs=1e-12) and bar["sd"] == pytest.approx(
        row["demo_r2_sd"]
    )
    labels = svg_texts(res / "plots" / "representation.svg")
    assert f"{row['demo_r2']:.3f}" in labels and f"{row['task_r2']:.3f}" in labels

    strategies = pl.read_csv(res / "online" / "strategies.csv")
    drawn = plot_data(res / "plots" / "online_success.svg")
    for r in strategies.iter_rows(named=True):
        d = drawn.filter((pl.col("task") == r["task"]) & (pl.col("strategy") == r["strategy"])).row(
            0, named=True
        )
        assert (d["rate"], d["wilson_lo"], d["wilson_hi"]) == pytest.approx(
            (r["rate"], r["wilson_lo"], r["wilson_hi"])
        )
        assert f"{r['successes']}/{r['episodes']}" in svg_texts(res / "plots" / "online_success.svg")

    pairs = pl.read_csv(res / "tables" / "matched_pairs.csv")
    overall = pairs.filter((pl.col("probe_set") == "primary probe") & (pl.col("scope") == "overall")).row(
        0, named=True
    )
    drawn = (
        plot_data(res / "plots" / "matched_pairs.svg")
        .filter(pl.col("task") == "all tasks")
        .row(0, named=True)
    )
    assert (drawn["pair_acc"], drawn["shuffle_acc"]) == pytest.approx(
        (overall["pair_acc"], overall["shuffle_acc"])
    )

    tasks = pl.read_csv(res / "tables" / "goal_swap_tasks.csv")
    drawn = plot_data(res / "plots" / "goal_swap.svg")
    for (backbone, task), rows in tasks.group_by("backbone", "task"):
        d = drawn.filter((pl.col("backbone") == backbone) & (pl.col("task") == task))
        assert d["score_delta"][0] == pytest.approx(rows["score_delta"].mean(), abs=1e-12)

    compute = plot_data(res / "plots" / "online_compute.svg")
    assert sorted(compute["mean_wall_s"]) == pytest.approx(sorted(strategies["mean_wall_s"]))

    # value curves: every held-out frame of the primary probe (goal_rp/features, demo, seed 0), as predicted
    pred = pl.read_parquet(res / "probes/goal_rp/features/value_mc/demo/seed0/predictions.parquet")
    test = pred.filter(pl.col("role") == "test").sort("task", "episode_id", "t")
    drawn = plot_data(res / "plots" / "value_curves.svg").sort("task", "episode_id", "t")
    for col in ("episode_id", "t", "label", "score"):  # JSON keeps floats exactly
        assert drawn[col].to_list() == test[col].to_list(), col
    last = test.group_by("episode_id").agg(pl.col("label").sort_by("t").last())
    assert dict(drawn.group_by("episode_id").agg(pl.col("success").first()).iter_rows()) == {
        e: v > 0 for e, v in last.iter_rows()
    }

    diag = pl.read_csv(res / "tables" / "scorer_diagnostic.csv")
    drawn = plot_data(res / "plots" / "scorer_diagnostic.svg")
    assert drawn["task"].to_list() == diag["task"].to_list() == ["turn_on_the_stove"]
    assert drawn["mixed_replans"].to_list() == diag["mixed_replans"].to_list()


@pytest.mark.workflow  # reads the tiny DAG's run
def test_filmstrip_draws_the_value_jobs_own_replans(tiny_run):
    """The filmstrip of the tiny family's value job: the numbers it drew are the replans table's (every
    candidate's score and reward, the choice), it shows the most mattering replan, the re-run reproduced the
    job (else no file), and the summary page inlines it."""
    from vlaprobe.reporting.filmstrips import choose, mattering
    from vlaprobe.reporting.plots import plot_data

    res = tiny_run / "results"
    svg = res / "plots/filmstrips/tiny/turn_on_the_stove.svg"
    table = pl.read_parquet(res / "online/tiny/s1/turn_on_the_stove/value.replans.parquet")
    drawn = plot_data(svg)
    episode, shown = choose(table, 3, 0)
    ep = table.filter(pl.col("episode_index") == episode).sort("replan")
    assert drawn["episode_index"].unique().to_list() == [episode]
    assert drawn.height == sum(len(s) for s in ep["scores"])
    for r in ep.iter_rows(named=True):
        rows = drawn.filter(pl.col("replan") == r["replan"]).sort("candidate")
        assert rows["score"].to_list() == r["scores"] and rows["reward"].to_list() == r["rewards"]
        assert rows["chosen"].to_list() == [c == r["chosen"] for c in range(len(r["scores"]))]
    assert sorted(drawn.filter(pl.col("shown"))["replan"].unique().to_list()) == shown
    assert int(mattering(table)["replan"][0]) in shown
    assert svg.read_text().count("<image") == len(shown) * len(ep["scores"][0])  # K frames per shown replan
    assert "turn on the stove: value, K=2, server s1" in (res / "report/summary.html").read_text()


def test_a_filmstrip_re_run_stopped_at_its_last_shown_replan_must_reproduce_the_job_that_far():
    from vlaprobe.reporting.filmstrips import check_reproduced

    table = pl.DataFrame(
        {
            "episode_index": [0] * 4 + [1],
            "replan": [0, 1, 2, 3, 0],
            "t": [0, 5, 10, 15, 0],
            "chosen": [1, 0, 1, 1, 0],
            "n_success": [0, 1, 0, 2, 0],
            "scores": [[0.1, 0.2], [0.3, 0.1], [0.0, 0.5], [0.2, 0.4], [0.1, 0.1]],
            "rewards": [[0.0, 0.0], [0.0, 1.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0]],
        }
    )
    rows = table.filter(pl.col("episode_index") == 0).head(3).to_dicts()
    check_reproduced(rows, table, 0, "job", last_replan=2)  # the first three replans, as the job had them
    with pytest.raises(ValueError, match="did not reproduce"):
        check_reproduced(rows[:2], table, 0, "job", last_replan=2)  # ended early: another episode
    with pytest.raises(ValueError, match="did not reproduce"):
        check_reproduced(rows, table, 0, "job")  # a whole re-run must have every replan
    changed = [dict(rows[0]), rows[1], {**rows[2], "chosen": 0}]
    with pytest.raises(ValueError, match="did not reproduce"):
        check_reproduced(changed, table, 0, "job", last_replan=2)
    # replayed replans (the job's choice executed, not branched again) carry no scores; only shown ones do
    bare = {"n_success": 0, "scores": [], "rewards": []}
    replayed = [{**rows[0], **bare}, rows[1], {**rows[2], **bare}]
    check_reproduced(replayed, table, 0, "job", last_replan=2, shown={1})
    for bad in (
        [replayed[0], {**rows[1], "scores": [0.3, 0.2]}, replayed[2]],  # a shown replan scored otherwise
        [{**replayed[0], "t": 1}, rows[1], replayed[2]],  # a replayed one at another step
        [replayed[0], rows[1], {**replayed[2], "chosen": 0}],
    ):  # ... or another choice
        with pytest.raises(ValueError, match="did not reproduce"):
            check_reproduced(bad, table, 0, "job", last_replan=2, shown={1})
    with pytest.raises(ValueError, match="did not reproduce"):
        check_reproduced(replayed, table, 0, "job", last_replan=2)  # without shown: every replan must branch


@pytest.mark.workflow  # reads the tiny DAG's run
def test_rollout_videos_draw_the_probe_file_on_the_rollout_frames(tiny_run):
    """Each task's MP4 holds a held-out success beside a failure where both exist: the numbers it drew are the
    primary probe's predictions of those episodes, its frames are the rollout's (H.264 is lossy: close, and
    closer to their own step than to another), and the summary page embeds it."""
    import av

    from vlaprobe.reporting.videos import BAND, read_video_meta
    from vlaprobe.storage.frames import decode_png

    res = tiny_run / "results"
    pred = pl.read_parquet(res / "probes/goal_rp/features/value_mc/demo/seed0/predictions.parquet")
    rollouts = pl.read_parquet(sorted((res / "rollouts").rglob("block*.parquet")))
    videos = sorted((res / "videos").rglob("*.mp4"))
    assert [v.stem for v in videos] == sorted(pred["task"].unique().to_list())
    outcomes = set()
    for video in videos:
        meta = read_video_meta(video)
        assert meta["task"] == video.stem
        for name, d in meta["episodes"].items():
            p = pred.filter(pl.col("episode_id") == d["episode_id"]).sort("t")
            assert d["role"] == "test" and p["role"].unique().to_list() == ["test"]
            assert d["score"] == pytest.approx(p["score"].to_list(), abs=5e-5)
            assert d["label"] == pytest.approx(p["label"].to_list(), abs=5e-5)
            ep = rollouts.filter(pl.col("episode_id") == d["episode_id"]).sort("t")
            assert d["T"] == ep.height and d["success"] == ep["success"][0] == (name == "success")
            outcomes.add(name)
        assert meta["frames"] == max(d["T"] for d in meta["episodes"].values())
        first = next(iter(meta["episodes"].values()))
        ep = rollouts.filter(pl.col("episode_id") == first["episode_id"]).sort("t")
        with av.open(str(video)) as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        h = frames[0].shape[0] - BAND
        t = first["T"] // 2
        shown = frames[t][:h, :h].astype(int)
        own = np.abs(shown - decode_png(ep["image"][t])).mean()
        other = np.abs(shown - decode_png(ep["image"][0 if t > 5 else -1])).mean()
        assert own < 12 and own < other
    assert outcomes == {"success", "failure"}
    html = (res / "report" / "summary.html").read_text()
    assert html.count("data:video/mp4;base64,") == len(videos)


@pytest.mark.workflow  # reads the tiny DAG's run
def test_layer_plot_is_the_seed_mean_per_layer(tiny_run, tiny_config):
    res = tiny_run / "results"
    metrics = read_metrics([str(p) for p in (res / "probes").rglob("metrics.json")])
    drawn = plot_data(res / "plots" / "probe_layers.svg")
    assert set(drawn["backbone"]) == {"efficientnet_lite0"}  # the only family probed at two layers
    for r in drawn.iter_rows(named=True):
        seeds = metrics.filter(
            (pl.col("backbone") == r["backbone"])
            & (pl.col("layer") == r["layer"])
            & (pl.col("split") == r["split"])
        )
        assert r["r2"] == pytest.approx(seeds["r2"].mean()) and r["seeds"] == seeds.height
    order = {r["layer"]: r["layer_index"] for r in drawn.iter_rows(named=True)}
    assert order == {"blocks.10": 0, "head": 1}  # the config's order, not alphabetical by accident
    fig, empty = layers_figure(metrics.filter(pl.col("backbone") == "proprio"), {"proprio": ["features"]})
    assert empty.is_empty()


def test_representation_plot_floors_exploding_r2_but_labels_the_real_value(tmp_path):
    rep = pl.DataFrame(
        {
            "family": ["a", "oracle"],
            "demo_best_layer": ["x", "y"],
            "demo_r2": [0.5, -3.2e15],
            "demo_r2_sd": [0.1, 1e15],
            "demo_seeds": [5, 5],
            "task_best_layer": ["x", None],
            "task_r2": [0.2, None],
            "task_r2_sd": [0.05, None],
            "task_seeds": [5, 0],
        }
    )
    fig, data = representation_figure(rep)
    ax = fig.axes[0]
    assert ax.get_ylim()[0] >= -1.06 and min(p.get_height() for p in ax.patches) == pytest.approx(-1.0)
    out = save_plot(fig, data, tmp_path / "r.svg")
    assert "-3.2e+15" in svg_texts(out)
    assert plot_data(out).height == 3  # the oracle's missing task split draws no bar


@pytest.mark.workflow  # reads the tiny DAG's run
def test_summary_markdown_and_html(tiny_run, tiny_config):
    """Provenance first, then the headline (Tables 1-3 as plots with what their size can detect, the value
    curves, a filmstrip), then the tables with long detail folded or linked; the settings list the tasks."""
    res = tiny_run / "results"
    md = (res / "report" / "summary.md").read_text()
    prov = json.loads((res / "report" / "provenance.json").read_text())
    assert set(prov) >= {"commit", "config", "config_sha", "date", "host", "command", "notes"}
    assert prov["config"].endswith("tiny.yaml") and f"--configfile {prov['config']}" in prov["command"]
    head, rest = md.split("## Tables", 1)
    assert head.startswith("# vlaprobe run summary\n\n> Run of commit ") and prov["config_sha"] in head
    for note in ("probe seed(s) per family", "pairs, Wilson 95%", "paired units"):
        assert note in head
    assert head.index("Table 1") < head.index("Table 2") < head.index("Table 3")
    for heading in ("Table 1", "Table 2", "Table 3", "compute accounting"):
        assert heading in rest
    assert (res / "tables" / "representation.md").read_text().strip() in rest
    assert "[goal_swap.csv](../tables/goal_swap.csv)" in rest  # per-probe detail: linked, not inlined
    links = re.findall(r"!\[[^]]*\]\(([^)]+)\)", md)
    assert len(links) == 9 and all((res / "report" / link).resolve().exists() for link in links)
    assert sum("filmstrips/" in link for link in links) == 1  # 8 plots, 1 filmstrip
    assert "| tasks | put_the_bowl_on_the_stove, turn_on_the_stove, put_the_cream_cheese_in_the_bowl |" in md
    html = (res / "report" / "summary.html").read_text()
    assert html.count("<svg") == 9 and "<table>" in html and "<details><summary>Goal swap (per probe)" in html
    first = html[: html.index("<h2>Tables</h2>")]  # what the first screen holds: provenance and the headline
    assert "Provenance." in first and prov["commit"] in first and "class='card'" in first
    assert "rollouts" in html and "seed 3" in html
    assert md.count("](../videos/") == 3


@pytest.mark.workflow  # reads the tiny DAG's run
def test_snakemake_report_is_self_contained_with_the_plots(root, tiny_config, tiny_run, tmp_path):
    out = tmp_path / "report.html"
    smk(root, tiny_run, "--cores", "1", "--configfile", str(tiny_config), "--report", str(out))
    html = out.read_text()
    assert html.lstrip().lower().startswith("<!doctype html")
    # Self-contained: no script, stylesheet or image fetched from elsewhere.
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=[\"']https?://", html)
    uris = dict(re.findall(r"filename=([a-z_]+\.svg);base64,([A-Za-z0-9+/=]+)", html))
    assert set(uris) >= {"representation.svg", "online_success.svg", "probe_layers.svg"}
    embedded = base64.b64decode(uris["representation.svg"])
    on_disk = (tiny_run / "results" / "plots" / "representation.svg").read_bytes()
    assert embedded == on_disk
    rep = pl.read_csv(tiny_run / "results" / "tables" / "representation.csv")
    assert f"{rep['demo_r2'][0]:.3f}" in svg_texts(embedded)
    # Captions name the config the numbers came from.
    assert "rollout seed 3" in html and "probe seeds 0, 1" in html
    assert np.isfinite(rep["demo_r2"][0])


@pytest.mark.workflow  # reads the tiny DAG's run
def test_the_results_page_of_a_run_carries_its_provenance_on_every_table(tiny_run, tmp_path):
    from vlaprobe.cli import main
    from vlaprobe.reporting.summary import tables_without_provenance

    assert (
        main(["results-page", "--results", str(tiny_run / "results"), "--out", str(tmp_path / "page")]) == 0
    )
    page = (tmp_path / "page" / "index.md").read_text()
    prov = json.loads((tiny_run / "results" / "report" / "provenance.json").read_text())

    def n_tables(text: str) -> int:  # a Markdown table's header rule starts its line
        return sum(line.startswith("|---") for line in text.splitlines())

    assert n_tables(page) >= 3 and not tables_without_provenance(page)
    assert f"effective config sha {prov['config_sha']}" in page and prov["commit"] in page
    for figure in re.findall(r"!\[[^]]*\]\(([^)]+)\)", page):
        assert (tmp_path / "page" / figure).stat().st_size > 0, figure
    # a page of one part of the run: that table alone, with its provenance
    args = [
        "--results",
        str(tiny_run / "results"),
        "--out",
        str(tmp_path / "one"),
        "--sections",
        "scorer_diagnostic",
    ]
    assert main(["results-page", *args]) == 0
    one = (tmp_path / "one" / "index.md").read_text()
    assert n_tables(one) == 1 and "## Rescue branches and the scorer diagnostic" in one
    assert not tables_without_provenance(one) and "value_curves" not in one


@pytest.mark.workflow  # reads the tiny DAG's run
def test_a_table_the_run_did_not_make_stays_off_its_pages(root, tiny_run, tiny_config, tmp_path):
    """A table and plot an earlier config left in results/ (here the scorer diagnostic's, which this summary is
    told its DAG did not make) appear neither on the summary nor on the results page built from it."""
    import shutil

    from vlaprobe.config import workflow_config
    from vlaprobe.reporting.summary import write_results_page, write_summary

    res = tmp_path / "results"
    for part in ("tables", "plots"):
        shutil.copytree(tiny_run / "results" / part, res / part)
    assert (res / "tables" / "scorer_diagnostic.csv").exists() and (
        res / "plots" / "scorer_diagnostic.svg"
    ).exists()
    made = [str(p) for p in (res / "tables").glob("*.csv") if p.stem != "scorer_diagnostic"]
    plots = [str(p) for p in (res / "plots").glob("*.svg") if p.stem != "scorer_diagnostic"]
    source = workflow_config([tiny_config])[1]
    out = {"md_out": res / "report" / "summary.md", "html_out": res / "report" / "summary.html"}
    (res / "report").mkdir()
    kept = {"source": source, "basedir": root, "provenance_out": res / "report" / "provenance.json"}
    write_summary([], res / "tables", plots, **out, **kept, tables=made)
    title = "Rescue branches and the scorer diagnostic"
    assert title not in out["md_out"].read_text() and title not in out["html_out"].read_text()
    assert "representation" in json.loads(kept["provenance_out"].read_text())["tables"]
    page = write_results_page(res, tmp_path / "page").read_text()
    assert title not in page and not (tmp_path / "page" / "scorer_diagnostic.svg").exists()
    assert "## Table 1" in page
    # without the list of the tables the run made, every table in the directory is shown
    write_summary([], res / "tables", plots, **out, **kept)
    assert title in out["md_out"].read_text()
    assert title in write_results_page(res, tmp_path / "all").read_text()


def test_the_reproduce_command_gives_snakemake_every_layered_file():
    """Snakemake's own parser keeps only the last of a repeated --configfile: the reproduce command of a
    layered config names its files after one flag, and Snakemake reads them all, in order, with the values."""
    import shlex
    from pathlib import Path

    from snakemake.cli import get_argument_parser

    from vlaprobe.reporting.summary import reproduce_command

    source = {
        "files": ["config/config.yaml", "config/diagnostic.yaml"],
        "given": True,
        "overrides": {"seed": 3},
    }
    command = shlex.split(reproduce_command(source))
    assert command[0] == "snakemake"
    args = get_argument_parser().parse_args(command[1:])
    assert [str(f) for f in args.configfile] == source["files"] and args.config == ["seed=3"]
    repeated = get_argument_parser().parse_args(["--configfile", "a.yaml", "--configfile", "b.yaml"])
    assert repeated.configfile == [Path("b.yaml")]  # why one flag: a repeated one drops the first file
    assert "--configfile" not in reproduce_command({"files": ["config/config.yaml"], "given": False})
