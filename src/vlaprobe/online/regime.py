"""The regime of a stochastic policy, physics only: ``calibrate`` (success rate against temperature per
task, for both decodes: ``greedy``, the policy's seeded standard draw, and ``sample``, every chunk from the
rollout stream) and ``regime_table``/``regime_summary`` (paired greedy vs random units of an online family,
exactly as its online jobs run them, with Wilson intervals, the paired bootstrap CI and the McNemar p), the
screening that places a family's tasks before any value episode."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable

import polars as pl

from ..policies import make_policy
from ..rollouts import run_episode

log = logging.getLogger(__name__)


def calibrate(
    suite: str,
    tasks: Iterable[str],
    temperatures: Iterable[float],
    *,
    n_init: int = 10,
    seed: int = 0,
    modes: Iterable[str] = ("greedy", "sample"),
    replan_every: int = 5,
    max_steps: int | None = None,
    policy: str = "scripted_expert",
    **policy_options,
) -> pl.DataFrame:
    """One row per (task, temperature, mode): episodes, successes, success rate, mean steps of successes."""
    from ..sim import make_env

    rows = []
    for task in tasks:
        env = make_env(suite, task, cameras=(), max_steps=max_steps)
        for temp in temperatures:
            pol = make_policy(policy, task, **{**policy_options, "temperature": float(temp)})
            for mode in modes:
                t0 = time.perf_counter()
                wins, steps = 0, []
                for i in range(n_init):
                    ep = run_episode(
                        env,
                        pol,
                        suite=suite,
                        task=task,
                        base_seed=seed,
                        episode_index=i,
                        replan_every=replan_every,
                        mode=mode,
                        record=False,
                    )
                    wins += ep.success
                    if ep.success:
                        steps.append(ep.T)
                rows.append(
                    {
                        "suite": suite,
                        "task": task,
                        "temperature": float(temp),
                        "mode": mode,
                        "episodes": n_init,
                        "successes": wins,
                        "success_rate": wins / n_init,
                        "mean_steps_success": sum(steps) / len(steps) if steps else None,
                    }
                )
                log.info(
                    "%s T=%.2f %s: %d/%d successes (%.0f s)",
                    task,
                    temp,
                    mode,
                    wins,
                    n_init,
                    time.perf_counter() - t0,
                )
        env.close()
    return pl.DataFrame(rows)


def _regime_part(args: tuple) -> list[dict]:
    """One worker's share of ``regime_table``: some units of one (task, strategy), physics only."""
    from .job import OnlineJob, run_online_episode
    from .strategies import make_strategy

    suite, task, strategy, units, seed, K, h, max_steps, policy, options = args
    job = OnlineJob(
        family="regime",
        server="screen",
        server_seed=seed,
        suite=suite,
        task=task,
        strategy=strategy,
        episodes=max(units) + 1,
        K=K,
        h=h,
        policy=policy,
        policy_options=options,
        cameras=(),
        max_steps=max_steps,
    )
    env = job.make_env()  # no cameras: physics only, so no render backend to prepare
    pol, strat, rows = job.make_policy(), make_strategy(strategy), []
    for i in units:
        t0 = time.perf_counter()
        record, _ = run_online_episode(env, pol, strat, job, i)
        rows.append(
            {
                k: record[k]
                for k in (
                    "task",
                    "episode_index",
                    "episode_seed",
                    "init_index",
                    "strategy",
                    "success",
                    "steps",
                )
            }
            | {"wall_s": time.perf_counter() - t0}
        )
        log.info(
            "%s %s unit %d: success=%s steps=%d (%.1f s)",
            task,
            strategy,
            i,
            record["success"],
            record["steps"],
            rows[-1]["wall_s"],
        )
    env.close()
    return rows


def regime_table(
    suite: str,
    task_options: dict[str, dict],
    *,
    units: int = 50,
    seed: int = 0,
    K: int = 16,
    h: int = 5,
    strategies: Iterable[str] = ("greedy", "random"),
    max_steps: int = 300,
    policy: str = "scripted_expert",
    jobs: int = 1,
) -> pl.DataFrame:
    """Paired units of strategies that need no probe, physics only: unit i of a task is episode seed
    (``seed``, suite/task, i) from official state ``i % 50`` under every strategy, exactly as an online
    job runs it (same replan cadence, same candidate seeds). ``task_options`` maps each task to its policy
    options. One row per (task, unit, strategy); ``jobs`` worker processes share the work."""
    from .strategies import needs_probe

    strategies = list(strategies)
    if units < 1:
        raise ValueError(f"units must be >= 1, got {units}")
    if any(needs_probe(s) for s in strategies):
        raise ValueError("the regime screening runs strategies without a probe (greedy, random, reward_only)")
    n_split = max(
        1, -(-2 * jobs // (len(task_options) * len(strategies)))
    )  # enough parts to keep workers busy
    parts = [
        (suite, task, s, list(range(units))[j::n_split], seed, K, h, max_steps, policy, opts)
        for task, opts in task_options.items()
        for s in strategies
        for j in range(n_split)
        if j < units
    ]
    if jobs > 1:
        import multiprocessing as mp

        from ..runtime import start_job

        handlers = logging.getLogger("vlaprobe").handlers
        log_file = next((h.baseFilename for h in handlers if isinstance(h, logging.FileHandler)), None)
        with mp.get_context("spawn").Pool(jobs, initializer=start_job, initargs=(log_file,)) as pool:
            out = pool.map(_regime_part, parts, chunksize=1)  # workers log each unit like this process
    else:
        out = [_regime_part(p) for p in parts]
    rows = [r for part in out for r in part]
    return pl.DataFrame(rows).sort("task", "episode_index", "strategy")


def regime_summary(
    table: pl.DataFrame, baseline: str = "greedy", n_boot: int = 10000, seed: int = 0
) -> pl.DataFrame:
    """Per task and pooled (``all``): each strategy's successes with a Wilson 95% interval, and each other
    strategy minus ``baseline`` over paired units (points, paired bootstrap 95% CI, exact McNemar p), from
    the online merge's own ``strategy_table`` and ``contrast``."""
    from .merge import contrast, strategy_table

    df = table.with_columns(
        pl.lit("regime").alias("family"),
        pl.lit("screen").alias("server"),
        *(
            pl.lit(v).alias(c)
            for c, v in (("K", 0), ("temperature", float("nan")), ("steps", 0), ("wall_s", 0.0))
            if c not in table.columns
        ),
    )
    per = strategy_table(df)
    others = [s for s in table["strategy"].unique(maintain_order=True) if s != baseline]
    cons = {s: contrast(df, s, baseline, n_boot, seed) for s in others}
    out = []
    for task in ["all", *table["task"].unique(maintain_order=True)]:
        rates = {r["strategy"]: r for r in per.filter(pl.col("task") == task).iter_rows(named=True)}
        row: dict = {"task": task, "units": rates[baseline]["episodes"]}
        for s in [baseline, *others]:
            r = rates[s]
            row |= {
                f"{s}_successes": r["successes"],
                f"{s}_rate": r["rate"],
                f"{s}_lo": r["wilson_lo"],
                f"{s}_hi": r["wilson_hi"],
            }
        for s in others:
            c = cons[s].filter(pl.col("task") == task).row(0, named=True)
            row |= {
                f"{s}_minus_{baseline}_pts": c["diff_pts"],
                f"{s}_minus_{baseline}_lo": c["boot_lo_pts"],
                f"{s}_minus_{baseline}_hi": c["boot_hi_pts"],
                f"{s}_mcnemar_p": c["mcnemar_p"],
            }
        out.append(row)
    return pl.DataFrame(out)


def regime_lines(summary: pl.DataFrame, baseline: str = "greedy") -> list[str]:
    """A ``regime_summary`` as one readable line per task."""
    strategies = [c[: -len("_successes")] for c in summary.columns if c.endswith("_successes")]
    lines = []
    for r in summary.iter_rows(named=True):
        parts = [f"{r['task']}: {r['units']} units"]
        for s in strategies:
            parts.append(
                f"{s} {r[f'{s}_successes']}/{r['units']} ({100 * r[f'{s}_rate']:.0f}%, Wilson "
                f"[{100 * r[f'{s}_lo']:.0f}, {100 * r[f'{s}_hi']:.0f}])"
            )
        for s in strategies:
            if s != baseline:
                parts.append(
                    f"{s} - {baseline} {r[f'{s}_minus_{baseline}_pts']:+.1f} pts (bootstrap 95% "
                    f"[{r[f'{s}_minus_{baseline}_lo']:+.1f}, {r[f'{s}_minus_{baseline}_hi']:+.1f}], McNemar "
                    f"p = {r[f'{s}_mcnemar_p']:.3g})"
                )
        lines.append("; ".join(parts))
    return lines


def run_screening(settings: dict, out: str) -> pl.DataFrame:
    """One (family, task) screening job of the DAG (``config.screening_params``): paired greedy and random
    units of the task, physics only (``regime_table``), written to ``out`` with its identity record; the
    power table reads their discordance."""
    from ..storage import parquet
    from ..storage.atomic import atomic_outputs
    from ..storage.identity import config_sha, identity_metadata

    s = dict(settings)
    table = regime_table(
        s["suite"],
        {s["task"]: s["policy_options"]},
        units=s["units"],
        seed=s["seed"],
        K=s["K"],
        h=s["h"],
        strategies=("greedy", "random"),
        max_steps=s["max_steps"],
        policy=s["policy"],
    ).with_columns(pl.lit(s["family"]).alias("family"))
    meta = identity_metadata(
        {
            "artifact": "online_screening",
            "family": s["family"],
            "task": s["task"],
            "config_sha": config_sha(s),
        }
    )
    with atomic_outputs({"out": out}) as tmp:
        parquet.write_table(table.to_arrow().replace_schema_metadata(meta), tmp["out"])
    return table
