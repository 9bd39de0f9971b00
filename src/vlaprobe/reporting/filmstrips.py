"""Candidate filmstrips of value-guided episodes: at a few replans, the K candidates' end frames with their
probe scores, rewards and outcomes, the chosen one framed, and the chosen score along the episode.

The frames are not stored by the online jobs: the episode is re-run from its job settings (every draw is
seeded, every branch starts from an exact snapshot) up to the last replan shown, replaying the job's own
choices at the replans not shown and branching again at those shown, which must reproduce the job's
replans table (choices and steps throughout, the shown replans' scores, rewards and successes), else the
filmstrip is refused. Replans shown:
those where the choice mattered most (the candidates disagree on success, then the widest score range) and
one seeded draw among the rest.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import polars as pl

from .. import seeds
from ..storage import parquet

log = logging.getLogger(__name__)


def mattering(replans: pl.DataFrame) -> pl.DataFrame:
    """Per replan how much its choice mattered: ``split`` (candidates disagree on success) first, then
    the range of the probe's scores; most first."""
    return replans.with_columns(
        split=(pl.col("n_success") > 0) & (pl.col("n_success") < pl.col("scores").list.len()),
        spread=pl.col("scores").list.max() - pl.col("scores").list.min(),
    ).sort(["split", "spread", "episode_index", "replan"], descending=[True, True, False, False])


def choose(replans: pl.DataFrame, n: int, seed: int) -> tuple[int, list[int]]:
    """(episode, replans to show): the episode of the replan that mattered most, its ``n - 1`` most
    mattering replans and one seeded draw among its others (sorted)."""
    ranked = mattering(replans)
    if ranked.is_empty():
        raise ValueError("filmstrip: the replans table is empty")
    episode = int(ranked["episode_index"][0])
    mine = ranked.filter(pl.col("episode_index") == episode)["replan"].to_list()
    top = mine[: max(1, n - 1)]
    rest = sorted(set(mine) - set(top))
    if rest and n > 1:
        top.append(rest[int(seeds.generator(seed).integers(len(rest)))])
    return episode, sorted(top)


class _Replaying:
    """A job's branching strategy at the replans a filmstrip shows; at the others, the choice the job's table
    records among the same K sampled candidates (the policy sees the same calls), executed without running
    or scoring the K branches: a committed branch's end state is the state its prefix reaches when executed
    (snapshots are exact, physics is deterministic), which the branch pool's workers rely on as well."""

    def __init__(self, strategy, chosen: dict[int, int], shown: set[int]):
        self.strategy, self.chosen, self.shown = strategy, chosen, shown
        self.name, self.needs_probe, self.branches = strategy.name, strategy.needs_probe, strategy.branches

    def replan(self, env, policy, obs, ep_seed: int, r: int, K: int, h: int, scorer=None, branches=None):
        from ..online.strategies import Replan, sample_candidates

        if r in self.shown or r not in self.chosen:
            return self.strategy.replan(env, policy, obs, ep_seed, r, K, h, scorer, branches)
        cands = sample_candidates(policy, obs, ep_seed, r, K, h)
        return Replan(prefix=cands[self.chosen[r]], chosen=self.chosen[r])


def capture_episode(
    job,
    episode_index: int,
    wanted: set[int],
    chosen: dict[int, int] | None = None,
) -> tuple[list[dict], dict[int, dict]]:
    """Re-run one episode of an online job up to the last ``wanted`` replan: (its replan rows, {replan: the
    candidates' end frames, scores, rewards, outcomes, the choice and t}) for the ``wanted`` replans.
    ``chosen`` (replan -> the job's choice, from its replans table): the other replans replay that choice
    instead of branching again (``_Replaying``: 3 shown replans of 60 cost 3 replans' branches, not 60);
    their rows then carry no scores. Without it every replan branches and scores as the job did."""
    from ..online.job import job_scorer, run_online_episode
    from ..online.strategies import make_strategy

    strategy = make_strategy(job.strategy)
    if not strategy.branches:
        raise ValueError(f"filmstrip: strategy {job.strategy!r} runs no candidates' branches")
    if chosen is not None:
        strategy = _Replaying(strategy, chosen, set(wanted))
    policy = job.make_policy()
    job.prepare_backend()
    env = job.make_env()
    frames: dict[int, dict] = {}
    camera = job.cameras[0]

    def keep(r: int, t: int, plan) -> None:
        if r in wanted:
            frames[r] = {
                "t": t,
                "chosen": plan.chosen,
                "scores": list(plan.scores),
                "rewards": list(plan.rewards),
                "successes": list(plan.successes),
                "images": [o["images"][camera] for o in plan.ends],
            }

    try:
        _, rows = run_online_episode(
            env, policy, strategy, job, episode_index, job_scorer(job), capture=keep, last_replan=max(wanted)
        )
    finally:
        env.close()
    return rows, frames


def check_reproduced(
    rows: list[dict],
    table: pl.DataFrame,
    episode_index: int,
    where: str,
    last_replan: int | None = None,
    shown: set[int] | None = None,
) -> None:
    """The re-run's replans equal the job's (choice, successes, scores, rewards), up to ``last_replan`` where
    the re-run stopped there, else refuse. ``shown``: only those replans branched again (``capture_episode``
    with the job's choices); the others must agree on their step and choice, and any state they reached
    otherwise would show in the later shown replans' scores."""
    ref = table.filter(pl.col("episode_index") == episode_index).sort("replan")
    if last_replan is not None:
        ref = ref.filter(pl.col("replan") <= last_replan)
    cols = ["replan", "t", "chosen", "n_success", "scores", "rewards"]
    mine = pl.DataFrame([{c: r[c] for c in cols} for r in rows], schema={c: ref.schema[c] for c in cols})
    if shown is not None:
        branched = pl.col("replan").is_in(sorted(shown))
        same = mine.select(cols[:3]).equals(ref.select(cols[:3])) and mine.filter(branched).equals(
            ref.select(cols).filter(branched)
        )
    else:
        same = mine.equals(ref.select(cols))
    if not same:
        raise ValueError(
            f"filmstrip: re-running episode {episode_index} of {where} did not reproduce its replans "
            f"(other code or settings than the job's?); refusing to draw candidates it did not choose"
        )


def filmstrip_figure(frames: dict[int, dict], trace: pl.DataFrame, title: str):
    """(figure, data): one row of K candidate end frames per shown replan, the chosen one framed, each titled
    with its score, reward and outcome; below, the chosen candidate's score against t. ``data`` has one row
    per (replan, candidate) of the episode, ``shown`` marking the drawn frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = sorted(frames)
    k = max(len(frames[r]["images"]) for r in shown) if shown else 1
    fig = plt.figure(figsize=(1.25 * k + 0.6, 1.45 * len(shown) + 2.0), layout="constrained")
    grid = fig.add_gridspec(len(shown) + 1, k, height_ratios=[1.0] * len(shown) + [1.1])
    for row, r in enumerate(shown):
        f = frames[r]
        for c, image in enumerate(f["images"]):
            ax = fig.add_subplot(grid[row, c])
            ax.imshow(image, interpolation="nearest")
            ax.set_xticks([]), ax.set_yticks([])
            picked = c == f["chosen"]
            for side in ax.spines.values():
                side.set_color("tab:blue" if picked else "0.8")
                side.set_linewidth(3 if picked else 0.5)
            mark = "success" if f["successes"][c] else ""
            ax.set_title(
                f"{'chosen ' if picked else ''}s={f['scores'][c]:.3f}\nr={f['rewards'][c]:.2f} {mark}",
                fontsize=6,
                color="tab:blue" if picked else "black",
            )
            if c == 0:
                ax.set_ylabel(f"replan {r}\nt={f['t']}", fontsize=7)
    ax = fig.add_subplot(grid[len(shown), :])
    chosen = trace.filter(pl.col("chosen"))
    ax.plot(chosen["t"], chosen["score"], color="tab:blue", lw=1.0, marker=".", ms=3)
    for r in shown:
        ax.axvline(frames[r]["t"], color="0.7", lw=0.6, ls=":")
    ax.set_xlabel("t (step)", fontsize=7)
    ax.set_ylabel("chosen score", fontsize=7)
    ax.tick_params(labelsize=6)
    fig.suptitle(title, fontsize=8)
    return fig, trace.with_columns(shown=pl.col("replan").is_in(shown))


def episode_trace(table: pl.DataFrame, episode_index: int) -> pl.DataFrame:
    """One row per (replan, candidate) of an episode: t, score, reward, whether it was chosen."""
    ep = table.filter(pl.col("episode_index") == episode_index).sort("replan")
    rows = [
        {
            "episode_index": episode_index,
            "replan": r["replan"],
            "t": r["t"],
            "candidate": c,
            "score": s,
            "reward": w,
            "chosen": c == r["chosen"],
        }
        for r in ep.iter_rows(named=True)
        for c, (s, w) in enumerate(zip(r["scores"], r["rewards"]))
    ]
    return pl.DataFrame(
        rows,
        schema={
            "episode_index": pl.Int32,
            "replan": pl.Int32,
            "t": pl.Int32,
            "candidate": pl.Int32,
            "score": pl.Float64,
            "reward": pl.Float64,
            "chosen": pl.Boolean,
        },
    )


def write_filmstrip(
    job_params: dict[str, Any],
    probe_path: str | None,
    replans_path: str,
    out: str | Path,
    n: int = 3,
    seed: int = 0,
    embeddings: str | None = None,
) -> Path:
    """The filmstrip SVG of one value-guided online job (its replans table beside it), numbers embedded;
    ``embeddings``: the scorer's stored instruction embeddings (``ProbeScorer``)."""
    from ..online.job import OnlineJob
    from ..storage.atomic import atomic_outputs
    from .plots import save_plot

    settings = dict(job_params)
    if settings.get("probe") is not None:
        settings["probe"] = {**settings["probe"], "path": probe_path, "embeddings": embeddings}
    job = OnlineJob(**settings)
    table = parquet.read_frame(replans_path)
    episode, shown = choose(table, n, seed)
    log.info("filmstrip of %s: episode %d, replans %s", replans_path, episode, shown)
    ep = table.filter(pl.col("episode_index") == episode)
    rows, frames = capture_episode(job, episode, set(shown), dict(zip(ep["replan"], ep["chosen"])))
    check_reproduced(rows, table, episode, replans_path, last_replan=max(shown), shown=set(shown))
    title = (
        f"{job.task.replace('_', ' ')}: {job.strategy}, K={job.K}, server {job.server}, episode {episode} "
        f"(blue: chosen; s: probe score, r: reward)"
    )
    fig, data = filmstrip_figure(frames, episode_trace(table, episode), title)
    with atomic_outputs({"out": out}) as tmp:
        save_plot(fig, data, tmp["out"])
    return Path(out)
