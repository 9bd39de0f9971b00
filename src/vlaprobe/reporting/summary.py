"""The run summary: every stage's tables and plots in one Markdown file and one self-contained HTML page.

The Markdown (``results/report/summary.md``) links the plot SVGs; the HTML inlines them, so it opens in a
browser on its own and is what ``snakemake --report`` shows under "Summary".
"""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path

import polars as pl

from .tables import format_cell

# Table stem -> the heading it gets in the summary, in reading order.
SECTIONS = {
    "representation": "Table 1: value-probe R² per feature family",
    "matched_pairs": "Table 2: matched pairs and the label-shuffle control",
    "goal_swap": "Goal swap (per probe)",
    "goal_swap_tasks": "Goal swap (per task)",
    "online": "Table 3: online best-of-K selection",
    "online_compute": "Online compute accounting",
    "online_regime": "Online task regimes",
    "scorer_diagnostic": "Rescue branches and the scorer diagnostic",
}


def config_facts(cfg: dict, source: str | None = None) -> list[tuple[str, str]]:
    """The settings a reader needs to place the numbers: the config's files and hash (``source``, from
    ``config.describe_source``), suite, sizes, backbones, seeds, online families."""
    ro, pr = cfg["rollouts"], cfg.get("probes", {})
    tasks = cfg.get("tasks")
    facts = [("config", source)] if source else []
    facts += [
        ("suite", cfg["suite"]),
        ("tasks", "all of the suite that the policy runs" if tasks in (None, "all") else ", ".join(tasks)),
        ("policy", str(cfg.get("policy", {}).get("name", ""))),
        (
            "rollouts",
            f"seed {ro['seed']}, {ro['blocks']} block(s) x {ro['episodes_per_block']} episodes per task",
        ),
        ("backbones", ", ".join(b["name"] for b in cfg.get("backbones", []))),
        ("probe seeds", ", ".join(str(s) for s in pr.get("seeds", []))),
    ]
    for f in cfg.get("online", {}).get("families", []):
        servers = ", ".join(f"{k}={v}" for k, v in f["servers"].items())
        facts.append(
            (
                f"online family {f['name']}",
                f"tasks {', '.join(f['tasks'])}; K={f.get('K')}, h={f.get('h')}; servers {servers}; "
                f"{f.get('episodes_per_server', 1)} episode(s) per server",
            )
        )
    return facts


def _section_tables(tables_dir: Path) -> list[tuple[str, str]]:
    return [(stem, title) for stem, title in SECTIONS.items() if (tables_dir / f"{stem}.csv").exists()]


def summary_markdown(
    facts: list[tuple[str, str]],
    tables_dir: str | Path,
    plots: list[str],
    out: str | Path,
    videos: list[str] = (),
) -> str:
    """The Markdown summary: ``facts`` (``config_facts``), each table's Markdown (as written by vlaprobe.reporting.tables), and links
    to the plots and videos relative to ``out``."""
    tables_dir, out = Path(tables_dir), Path(out)
    lines = ["# vlaprobe run summary", "", "| setting | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in facts]
    for stem, title in _section_tables(tables_dir):
        lines += ["", f"## {title}", "", (tables_dir / f"{stem}.md").read_text().strip()]
    if plots:
        lines += ["", "## Plots", ""]
        lines += [f"![{Path(p).stem}]({os.path.relpath(p, out.parent)})" for p in plots]
    if videos:
        lines += ["", "## Rollout videos", ""]
        lines += [f"- [{Path(v).stem}]({os.path.relpath(v, out.parent)})" for v in videos]
    return "\n".join(lines) + "\n"


def _html_table(df: pl.DataFrame, caption: str) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in df.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(format_cell(v, 4))}</td>" for v in row) + "</tr>"
        for row in df.rows()
    )
    return f"<table><caption>{html.escape(caption)}</caption><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def summary_html(
    facts: list[tuple[str, str]], tables_dir: str | Path, plots: list[str], videos: list[str] = ()
) -> str:
    """The same summary as one self-contained HTML page: tables as HTML, plots inlined as SVG, videos as
    data URIs."""
    tables_dir = Path(tables_dir)
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>vlaprobe run summary</title><style>"
        "body{font-family:sans-serif;margin:2em;max-width:80em}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #ccc;padding:2px 6px;font-size:12px}caption{text-align:left;font-style:italic}"
        "figure{margin:1em 0}</style></head><body><h1>vlaprobe run summary</h1>",
        _html_table(pl.DataFrame(facts, schema=["setting", "value"], orient="row"), "run settings"),
    ]
    for stem, title in _section_tables(tables_dir):
        caption = (tables_dir / f"{stem}.md").read_text().splitlines()[0]
        parts += [
            f"<h2>{html.escape(title)}</h2>",
            _html_table(pl.read_csv(tables_dir / f"{stem}.csv"), caption),
        ]
    if plots:
        parts.append("<h2>Plots</h2>")
        for p in plots:
            svg = Path(p).read_text()
            svg = svg[svg.index("<svg") :]  # drop the XML prolog and doctype: inline SVG
            parts.append(f"<figure>{svg}<figcaption>{html.escape(Path(p).stem)}</figcaption></figure>")
    if videos:
        parts.append(
            "<h2>Rollout videos</h2><p>Per task, a held-out success (green) beside a held-out failure "
            "(red), with the primary probe's value and the Monte-Carlo target under each frame.</p>"
        )
        for v in videos:
            data = base64.b64encode(Path(v).read_bytes()).decode()
            parts.append(
                f"<figure><video controls loop muted src='data:video/mp4;base64,{data}'></video>"
                f"<figcaption>{html.escape(Path(v).stem.replace('_', ' '))}</figcaption></figure>"
            )
    parts.append("</body></html>")
    return "\n".join(parts)


def preflight_facts(paths: list[str]) -> list[tuple[str, str]]:
    """The preflight's result (where the run had one) as summary facts."""
    import json

    out = []
    for p in paths:
        r = json.loads(Path(p).read_text())
        who = f"{r['policy']} ({r['model']})" if r.get("model") else r["policy"]
        out.append(
            (
                "preflight",
                f"{who}: {r['successes']}/{r['episodes']} greedy successes on {r['task']} "
                f"(floor {100 * r['min_success']:.0f}%): passed",
            )
        )
    return out


def write_summary(
    facts: list[tuple[str, str]],
    tables_dir: str | Path,
    plots: list[str],
    md_out: str | Path,
    html_out: str | Path,
    videos: list[str] = (),
    preflight: list[str] = (),
) -> None:
    from ..storage.atomic import atomic_outputs

    facts = list(facts) + preflight_facts(list(preflight))
    with atomic_outputs({"md": md_out, "html": html_out}) as tmp:
        tmp["md"].write_text(summary_markdown(facts, tables_dir, plots, md_out, videos))
        tmp["html"].write_text(summary_html(facts, tables_dir, plots, videos))
