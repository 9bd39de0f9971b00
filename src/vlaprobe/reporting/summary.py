"""The run summary: one Markdown file and one self-contained HTML page a researcher reads first.

Provenance first (the commit, the effective config's files and hash, date, host and the command that
reproduces the run), then the headline: Tables 1-3 as figures, each with its intervals and what its size can
detect, the value curves and a filmstrip; then every table, long per-probe and per-task detail folded away.
The HTML inlines its plots and videos, so it opens offline on its own and is what ``snakemake --report``
shows under "Summary". The same parts build the documentation's results page (:func:`write_results_page`).
"""

from __future__ import annotations

import base64
import datetime as dt
import html
import json
import os
import platform
import shutil
import subprocess
from dataclasses import asdict, dataclass
from pathlib import Path

import polars as pl

from .tables import format_cell

# Table stem -> the heading it gets in the summary, in reading order.
SECTIONS = {
    "representation": "Table 1: value-probe R² per feature family",
    "matched_pairs": "Table 2: matched pairs and the label-shuffle control",
    "online": "Table 3: online best-of-K selection",
    "online_power": "Power before compute: what each family's planned units can detect",
    "online_compute": "Online compute accounting",
    "online_regime": "Online task regimes",
    "scorer_diagnostic": "Rescue branches and the scorer diagnostic",
    "goal_swap": "Goal swap (per probe)",
    "goal_swap_tasks": "Goal swap (per task)",
}
# Tables of long per-seed, per-probe or per-task detail: folded in the HTML, linked as CSV in the Markdown.
FOLDED = {"goal_swap", "goal_swap_tasks"}
# The headline: each of Tables 1-3 as the plot that draws it.
HEADLINE = {"representation": "representation", "matched_pairs": "matched_pairs", "online": "online_success"}


@dataclass(frozen=True)
class Provenance:
    """Where a run's numbers come from: enough to find the code and config again and to rerun it."""

    commit: str
    config: str
    config_sha: str
    date: str
    host: str
    command: str
    vlaprobe: str

    def line(self) -> str:
        """The one-line provenance every published table carries."""
        return (
            f"Run of commit {self.commit}, config {self.config} (effective config sha {self.config_sha}), "
            f"{self.date} on {self.host}; reproduce with `{self.command}`."
        )


def _git(basedir: Path, *args: str) -> str | None:
    try:
        res = subprocess.run(["git", "-C", str(basedir), *args], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def reproduce_command(source: dict) -> str:
    """The command that reruns a run of config ``source`` (``config.workflow_config``'s provenance). Layered
    files follow one ``--configfile``: Snakemake keeps only the last of a repeated ``--configfile``."""
    parts = ["snakemake --cores 2"]
    if source.get("given", True):
        parts.append(" ".join(["--configfile", *source["files"]]))
    if source.get("overrides"):
        parts.append("--config " + " ".join(f"{k}={json.dumps(v)}" for k, v in source["overrides"].items()))
    return " ".join(parts)


def provenance(basedir: str | Path, source: dict) -> Provenance:
    """The provenance of a run finishing now: the workflow checkout's commit (marked where it has uncommitted
    changes to tracked files), the config's files and hash, the date (UTC) and host."""
    from .. import __version__

    commit = _git(Path(basedir), "rev-parse", "--short=12", "HEAD") or "unknown (not a git checkout)"
    if commit[0] != "u" and _git(Path(basedir), "status", "--porcelain", "--untracked-files=no"):
        commit += " with uncommitted changes"
    return Provenance(
        commit=commit,
        config=" + ".join(source["files"]),
        config_sha=source["sha"],
        date=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        host=platform.node() or "unknown host",
        command=reproduce_command(source),
        vlaprobe=__version__,
    )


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


def preflight_facts(paths: list[str]) -> list[tuple[str, str]]:
    """The preflight's result (where the run had one) as summary facts."""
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


# What each headline table's size can detect -------------------------------------------------------------


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def _representation_size(table: pl.DataFrame) -> str:
    seeds = int(table["demo_seeds"].max()) if "demo_seeds" in table.columns and table.height else 0
    sd = {
        s: table[f"{s}_r2_sd"].drop_nulls().max() for s in ("demo", "task") if f"{s}_r2_sd" in table.columns
    }
    spread = ", ".join(f"{s} split up to {v:.2f}" for s, v in sd.items() if v is not None)
    return (
        f"{seeds} probe seed(s) per family; the seed spread (sd) of a family's R² reaches {spread}: "
        f"differences between families smaller than about twice that are within seed noise."
    )


def _matched_pairs_size(table: pl.DataFrame) -> str:
    from ..stats import binomial_mde, wilson_interval

    rows = table.filter((pl.col("probe_set") == "primary probe") & (pl.col("scope") == "overall"))
    if not rows.height:
        return "no pairs"
    r = rows.row(0, named=True)
    n = int(str(r["pairs_or_runs"]).split()[0])
    if n == 0:
        return "0 pairs: nothing to detect"
    parts = []
    for key, what in (("pair_acc", "the probe"), ("shuffle_acc", "the label shuffle")):
        k = round(float(r[key]) * n)
        lo, hi = wilson_interval(k, n)
        parts.append(f"{what} {_pct(r[key])} [{_pct(lo)}, {_pct(hi)}]")
    mde = binomial_mde(n)
    detect = (
        f"an accuracy of {_pct(mde)} is the smallest the exact test against 50% detects with 80% power"
        if mde
        else "no accuracy is detectable against 50% with 80% power"
    )
    return (
        f"{n} pairs, Wilson 95%: {'; '.join(parts)}. At this size {detect}, were the pairs independent "
        f"(pairs share episodes, so the real bound is looser)."
    )


def _online_size(contrasts: pl.DataFrame) -> str:
    from ..stats import mcnemar_mde

    lines = []
    for r in contrasts.filter(pl.col("task") == "all").iter_rows(named=True):
        n, q = int(r["pairs"]), (int(r["a_only"]) + int(r["b_only"])) / max(int(r["pairs"]), 1)
        mde = mcnemar_mde(n, q) if q > 0 else None
        detect = (
            f"the smallest effect its exact McNemar test detects with 80% power at the observed discordance "
            f"{_pct(q)} is {100 * mde:.1f} points"
            if mde
            else f"at the observed discordance {_pct(q)} no effect reaches 80% power at this size"
        )
        lines.append(
            f"{r['family']}, {r['a']} - {r['b']}: {float(r['diff_pts']):+.1f} points on {n} paired units "
            f"(paired bootstrap 95% [{float(r['boot_lo_pts']):+.1f}, {float(r['boot_hi_pts']):+.1f}], McNemar "
            f"p = {float(r['mcnemar_p']):.3g}); {detect}"
        )
    return "; ".join(lines) + "." if lines else "no paired contrast"


def size_notes(
    tables_dir: str | Path, contrasts: str | Path | None = None, stems: set[str] | None = None
) -> dict[str, str]:
    """Per headline table, its intervals and what its size can detect, one sentence each (``stems``: only
    these tables of the directory, as ``_section_tables``)."""
    tables_dir = Path(tables_dir)
    has = lambda stem: _made(tables_dir, stem, stems)  # noqa: E731
    notes = {}
    if has("representation"):
        notes["representation"] = _representation_size(pl.read_csv(tables_dir / "representation.csv"))
    if has("matched_pairs"):
        notes["matched_pairs"] = _matched_pairs_size(pl.read_csv(tables_dir / "matched_pairs.csv"))
    if contrasts and Path(contrasts).exists():
        notes["online"] = _online_size(pl.read_csv(contrasts))
    if has("scorer_diagnostic"):
        notes["scorer_diagnostic"] = _diagnostic_size(pl.read_csv(tables_dir / "scorer_diagnostic.csv"))
    return notes


def _diagnostic_size(table: pl.DataFrame) -> str:
    """The scorer diagnostic's widest evidence (the pooled row of each family, else its task): its mixed
    replans and episodes, the AUC with its interval and test, and the interval's half-width as the smallest
    departure from chance its size resolves."""
    if "auc_lo" not in table.columns or not table.height:
        return "no mixed replans"
    parts = []
    for family in table["family"].unique(maintain_order=True).to_list():
        rows = table.filter(pl.col("family") == family)
        pooled = rows.filter(pl.col("task") == "all")
        for r in (pooled if pooled.height else rows).iter_rows(named=True):
            where = f"{family}" + ("" if r["task"] == "all" else f" {r['task']}")
            if not r["mixed_replans"] or r["mean_auc"] is None:
                parts.append(f"{where}: no mixed replans, nothing to rank")
                continue
            head = (
                f"{where}: {r['mixed_replans']} mixed replans in {r['episodes_mixed']} episodes, AUC "
                f"{r['mean_auc']:.2f}"
            )
            gain = f"top pick minus mean {100 * r['top_minus_mean']:+.1f} points"
            if r["auc_lo"] is None:
                parts.append(
                    f"{head} (permutation p = {r['p_auc']:.3g}), {gain}; too few episodes for an interval: "
                    f"the sample cannot bound the ranking"
                )
                continue
            half = (r["auc_hi"] - r["auc_lo"]) / 2
            parts.append(
                f"{head} [{r['auc_lo']:.2f}, {r['auc_hi']:.2f}] (permutation p = {r['p_auc']:.3g}); at this size "
                f"an AUC within about {half:.2f} of 0.5 is not told from chance; {gain} "
                f"[{100 * r['top_minus_mean_lo']:+.1f}, {100 * r['top_minus_mean_hi']:+.1f}]"
            )
    return "; ".join(parts) + "."


# The pages ----------------------------------------------------------------------------------------------


def _made(
    folder: Path, stem: str, made: set[str] | None, suffixes: tuple[str, ...] = (".csv", ".md")
) -> bool:
    """Whether a run's page shows table (or plot) ``stem``: its files are in ``folder`` and, where ``made`` is
    given (what the run's own DAG made), it is among them; what an earlier config left there is not."""
    return (made is None or stem in made) and all((folder / f"{stem}{s}").exists() for s in suffixes)


def _section_tables(tables_dir: Path, stems: set[str] | None = None) -> list[tuple[str, str]]:
    return [(stem, title) for stem, title in SECTIONS.items() if _made(tables_dir, stem, stems)]


def _by_stem(paths: list[str]) -> dict[str, str]:
    return {Path(p).stem: p for p in paths if "filmstrips" not in Path(p).parts}


def summary_markdown(
    facts: list[tuple[str, str]],
    tables_dir: str | Path,
    plots: list[str],
    out: str | Path,
    videos: list[str] = (),
    prov: Provenance | None = None,
    notes: dict[str, str] | None = None,
    stems: set[str] | None = None,
) -> str:
    """The Markdown summary: provenance, the headline (plots of Tables 1-3 with what their size can detect,
    the value curves, a filmstrip), each table's Markdown (as vlaprobe.reporting.tables writes it; long
    detail as a link to its CSV), the settings, and the videos, every link relative to ``out``."""
    tables_dir, out = Path(tables_dir), Path(out)
    rel = lambda p: os.path.relpath(p, out.parent)  # noqa: E731
    notes, plot = notes or {}, _by_stem(plots)
    strips = [p for p in plots if "filmstrips" in Path(p).parts]
    lines = ["# vlaprobe run summary", ""]
    if prov:
        lines += [f"> {prov.line()}", ""]
    lines += ["## Headline", ""]
    for stem, name in HEADLINE.items():
        if name in plot or stem in notes:
            lines += [f"**{SECTIONS[stem]}.** {notes.get(stem, '')}", ""]
            if name in plot:
                lines += [f"![{name}]({rel(plot[name])})", ""]
    for name in ("value_curves",):
        if name in plot:
            lines += [f"![{name}]({rel(plot[name])})", ""]
    if strips:
        lines += [f"![filmstrip]({rel(strips[0])})", ""]
    lines += ["## Tables", ""]
    for stem, title in _section_tables(tables_dir, stems):
        if stem in FOLDED:
            lines += [f"- {title}: [{stem}.csv]({rel(tables_dir / f'{stem}.csv')})"]
            continue
        lines += [f"### {title}", "", (tables_dir / f"{stem}.md").read_text().strip(), ""]
        if stem in notes and stem not in HEADLINE:
            lines += [f"*What its size can detect:* {notes[stem]}", ""]
    others = [p for name, p in plot.items() if name not in HEADLINE.values() and name != "value_curves"]
    if others or strips[1:]:
        lines += ["", "## More plots", ""] + [f"![{Path(p).stem}]({rel(p)})" for p in [*others, *strips[1:]]]
    lines += ["", "## Settings", "", "| setting | value |", "|---|---|"] + [
        f"| {k} | {v} |" for k, v in facts
    ]
    if videos:
        lines += ["", "## Rollout videos", ""] + [f"- [{Path(v).stem}]({rel(v)})" for v in videos]
    return "\n".join(lines) + "\n"


def _html_table(df: pl.DataFrame, caption: str) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in df.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(format_cell(v, 4))}</td>" for v in row) + "</tr>"
        for row in df.rows()
    )
    return (
        f"<table><caption>{html.escape(caption)}</caption><thead><tr>{head}</tr></thead>"
        f"<tbody>{body}</tbody></table>"
    )


def _svg(path: str | Path) -> str:
    svg = Path(path).read_text()
    return svg[svg.index("<svg") :]  # drop the XML prolog and doctype: inline SVG


STYLE = (
    "body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:76em;padding:0 1em;color:#222}"
    ".prov{background:#f3f6fa;border-left:4px solid #3a6ea5;padding:.6em 1em;font-size:14px}"
    ".prov code{font-size:13px}.grid{display:flex;flex-wrap:wrap;gap:1em}"
    ".card{flex:1 1 22em;border:1px solid #ddd;border-radius:6px;padding:.6em}.card svg{width:100%;height:auto}"
    ".card p{font-size:13px;margin:.3em 0}table{border-collapse:collapse;margin:1em 0}"
    "td,th{border:1px solid #ccc;padding:2px 6px;font-size:12px}caption{text-align:left;font-style:italic}"
    "figure{margin:1em 0}figure svg{max-width:100%;height:auto}details{margin:.8em 0}summary{cursor:pointer}"
)


def summary_html(
    facts: list[tuple[str, str]],
    tables_dir: str | Path,
    plots: list[str],
    videos: list[str] = (),
    prov: Provenance | None = None,
    notes: dict[str, str] | None = None,
    stems: set[str] | None = None,
) -> str:
    """The same summary as one self-contained HTML page: provenance and the headline cards on its first
    screen, then the tables (long detail folded), plots inlined as SVG and videos as data URIs."""
    tables_dir, notes, plot = Path(tables_dir), notes or {}, _by_stem(plots)
    strips = [p for p in plots if "filmstrips" in Path(p).parts]
    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>vlaprobe run summary</title><style>{STYLE}"
        "</style></head><body><h1>vlaprobe run summary</h1>"
    ]
    if prov:
        parts.append(
            f"<div class='prov'><b>Provenance.</b> commit <code>{html.escape(prov.commit)}</code> · config "
            f"<code>{html.escape(prov.config)}</code> (effective config sha <code>{prov.config_sha}</code>) · "
            f"{html.escape(prov.date)} · host <code>{html.escape(prov.host)}</code> · vlaprobe {prov.vlaprobe}"
            f"<br>Reproduce: <code>{html.escape(prov.command)}</code></div>"
        )
    cards = []
    for stem, name in HEADLINE.items():
        if name in plot or stem in notes:
            figure = _svg(plot[name]) if name in plot else ""
            cards.append(
                f"<div class='card'><b>{html.escape(SECTIONS[stem])}</b>{figure}"
                f"<p>{html.escape(notes.get(stem, ''))}</p></div>"
            )
    if cards:
        parts += ["<h2>Headline</h2><div class='grid'>", *cards, "</div>"]
    for name, title in (("value_curves", "The primary probe's value along held-out episodes"),):
        if name in plot:
            parts.append(f"<figure>{_svg(plot[name])}<figcaption>{title}</figcaption></figure>")
    if strips:
        parts.append(
            f"<figure>{_svg(strips[0])}<figcaption>Candidate filmstrip: "
            f"{html.escape(Path(strips[0]).stem.replace('_', ' '))}</figcaption></figure>"
        )
    parts.append("<h2>Tables</h2>")
    for stem, title in _section_tables(tables_dir, stems):
        caption = (tables_dir / f"{stem}.md").read_text().splitlines()[0]
        table = _html_table(pl.read_csv(tables_dir / f"{stem}.csv"), caption)
        if stem in FOLDED:
            parts.append(f"<details><summary>{html.escape(title)}</summary>{table}</details>")
        else:
            parts += [f"<h3>{html.escape(title)}</h3>", table]
            if stem in notes and stem not in HEADLINE:
                parts.append(
                    f"<p class='size'><b>What its size can detect:</b> {html.escape(notes[stem])}</p>"
                )
    others = [p for name, p in plot.items() if name not in HEADLINE.values() and name != "value_curves"]
    if others or strips[1:]:
        parts.append("<details><summary>More plots</summary>")
        for p in [*others, *strips[1:]]:
            parts.append(f"<figure>{_svg(p)}<figcaption>{html.escape(Path(p).stem)}</figcaption></figure>")
        parts.append("</details>")
    parts.append(
        "<details><summary>Settings</summary>"
        + _html_table(pl.DataFrame(facts, schema=["setting", "value"], orient="row"), "run settings")
        + "</details>"
    )
    if videos:
        parts.append(
            "<details><summary>Rollout videos</summary><p>Per task, a held-out success (green) beside a held-out "
            "failure (red), with the primary probe's value and the Monte-Carlo target under each frame.</p>"
        )
        for v in videos:
            data = base64.b64encode(Path(v).read_bytes()).decode()
            parts.append(
                f"<figure><video controls loop muted src='data:video/mp4;base64,{data}'></video>"
                f"<figcaption>{html.escape(Path(v).stem.replace('_', ' '))}</figcaption></figure>"
            )
        parts.append("</details>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_summary(
    facts: list[tuple[str, str]],
    tables_dir: str | Path,
    plots: list[str],
    md_out: str | Path,
    html_out: str | Path,
    videos: list[str] = (),
    preflight: list[str] = (),
    source: dict | None = None,
    basedir: str | Path = ".",
    contrasts: str | Path | None = None,
    provenance_out: str | Path | None = None,
    tables: list[str] | None = None,
) -> Provenance | None:
    """The summary page in Markdown and HTML (and the run's provenance as JSON at ``provenance_out``), from
    the run's tables, plots and videos; ``source`` is the config's provenance (``config.workflow_config``).
    ``tables``: the table files the run's DAG made (the rule's inputs); only they are shown, and the
    provenance record lists them and the plots for ``write_results_page``. Without it, every table in
    ``tables_dir``."""
    from ..storage.atomic import atomic_outputs

    facts = list(facts) + preflight_facts(list(preflight))
    prov = provenance(basedir, source) if source else None
    stems = None if tables is None else {Path(t).stem for t in tables}
    notes = size_notes(tables_dir, contrasts, stems)
    record = {**(asdict(prov) if prov else {}), "notes": notes, "plots": sorted(_by_stem(plots))}
    if stems is not None:
        record["tables"] = sorted(stems)
    outs = {"md": md_out, "html": html_out, **({"prov": provenance_out} if provenance_out else {})}
    with atomic_outputs(outs) as tmp:
        tmp["md"].write_text(summary_markdown(facts, tables_dir, plots, md_out, videos, prov, notes, stems))
        tmp["html"].write_text(summary_html(facts, tables_dir, plots, videos, prov, notes, stems))
        if provenance_out:
            tmp["prov"].write_text(json.dumps(record, indent=1))
    return prov


# The documentation's results page ----------------------------------------------------------------------

# Plots small enough to commit as SVG beside the results page; the value curves go as a PNG.
RESULT_PLOTS = ("representation", "matched_pairs", "online_success", "online_compute", "scorer_diagnostic")


def write_results_page(
    results: str | Path,
    out_dir: str | Path,
    title: str = "Results of the default run",
    sections: list[str] | None = None,
) -> Path:
    """The documentation's results page of a finished run (its ``results/`` directory): the headline tables'
    Markdown, each followed by the run's provenance line and what its size can detect, the headline plots as
    SVG and the value curves as PNG, into ``out_dir`` (``index.md`` and its figures). Every figure on the page
    comes from this run's files: the page quotes no other number, and shows only the tables and plots its
    provenance record lists as made by the run (``write_summary``). ``sections``: only these tables (keys of
    ``SECTIONS``, and ``value_curves``), for a page of one part of a run."""
    from .plots import plot_data, value_curves_figure

    known = [*SECTIONS, "value_curves"]
    unknown = sorted(set(sections or ()) - set(known))
    if unknown:
        raise ValueError(
            f"no section {', '.join(unknown)} of a results page; its sections: {', '.join(known)}"
        )
    wanted = set(sections) if sections else set(known)
    results, out_dir = Path(results), Path(out_dir)
    prov_file = results / "report" / "provenance.json"
    if not prov_file.exists():
        raise FileNotFoundError(
            f"no {prov_file}: run the workflow to its summary first (rule report_summary)"
        )
    try:
        record = json.loads(prov_file.read_text())
        notes = record.pop("notes", {}) if isinstance(record, dict) else {}
        # what the run's DAG made; a record that lists neither shows whatever results/ holds
        stems, plot_stems = (
            None if m is None else set(m) for m in (record.pop("tables", None), record.pop("plots", None))
        )
        prov = Provenance(**record)
    except (ValueError, TypeError, AttributeError) as exc:
        raise ValueError(
            f"{prov_file}: not a run's provenance record (as report_summary writes it): "
            f"{str(exc).splitlines()[0]}"
        ) from None
    out_dir.mkdir(parents=True, exist_ok=True)
    tables, plots = results / "tables", results / "plots"
    lines = [f"# {title}", "", f"Generated by `vlaprobe results-page` from one run. {prov.line()}", ""]

    def made_plot(name: str) -> bool:
        return _made(plots, name, plot_stems, (".svg",))

    for stem, title_ in SECTIONS.items():
        if stem in FOLDED or stem not in wanted or not _made(tables, stem, stems):
            continue
        lines += [f"## {title_}", "", (tables / f"{stem}.md").read_text().strip(), ""]
        lines += [f"*Provenance:* {prov.line()}", ""]
        if stem in notes:
            lines += [f"*What its size can detect:* {notes[stem]}", ""]
        plot = HEADLINE.get(stem)
        if plot and made_plot(plot):
            shutil.copyfile(plots / f"{plot}.svg", out_dir / f"{plot}.svg")
            lines += [f"![{plot}]({plot}.svg)", ""]
    extra = [p for p in RESULT_PLOTS if p not in HEADLINE.values() and p in wanted and made_plot(p)]
    for name in extra:
        shutil.copyfile(plots / f"{name}.svg", out_dir / f"{name}.svg")
        lines += [f"![{name}]({name}.svg)", ""]
    if "value_curves" in wanted and made_plot("value_curves"):
        data = plot_data(plots / "value_curves.svg").with_columns(pl.lit("test").alias("role"))
        fig, _ = value_curves_figure(data)
        fig.savefig(out_dir / "value_curves.png", dpi=72)
        lines += ["## Value along held-out episodes", "", "![value curves](value_curves.png)", ""]
        lines += [f"*Provenance:* {prov.line()}", ""]
    if not any(row.startswith("|") for row in "\n".join(lines).splitlines()):
        raise ValueError(f"{results}: no table that the run made (results/tables/*.md and *.csv) to publish")
    page = out_dir / "index.md"
    page.write_text("\n".join(lines).rstrip() + "\n")
    return page


def tables_without_provenance(page: str) -> list[str]:
    """The first line of every Markdown table of a results page not followed (after blank lines) by its
    provenance line: what a published page must not have (``write_results_page`` writes none)."""
    lines, missing, i = page.splitlines(), [], 0
    while i < len(lines):
        if lines[i].startswith("|") and (i == 0 or not lines[i - 1].startswith("|")):
            start = i
            while i < len(lines) and lines[i].startswith("|"):
                i += 1
            rest = [line for line in lines[i:] if line.strip()]
            if not (rest and rest[0].startswith("*Provenance:* Run of commit ")):
                missing.append(lines[start])
        i += 1
    return missing
