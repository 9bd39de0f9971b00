"""Regime measurements of a stochastic policy, physics only (no rendering unless a scorer needs it or the
branch ends are kept for one).

``calibrate``: success rate against temperature per task, for both decodes (``greedy``, the policy's
seeded standard draw, and ``sample``, every chunk from the rollout stream; one distribution, two streams).
``regime_table``/``regime_summary``: paired greedy vs random units of an online family, exactly as its
online jobs run them, with Wilson intervals, the paired bootstrap CI and the McNemar p. ``rescue_table``:
where greedy fails, how many of the K candidates of a replan lead to success when the policy's own greedy
decoding continues them; with a probe scorer, ``scorer_diagnostic`` says how well the probe ranks them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable

import numpy as np
import polars as pl

from . import parquet
from .episodes import start_episode
from .identity import config_sha, identity_metadata, identity_of
from .policies import chunk_prefix, make_policy
from .rollouts import run_episode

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
    from .sim import make_env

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


def _seen(env, pol, obs: dict) -> dict:
    """``obs`` with its camera images rendered (in place) where the policy reads them and a physics-only
    prefix left them out."""
    if getattr(pol, "reads_images", True) and not obs.get("images"):
        obs["images"] = env.render()
    return obs


def _greedy_step(env, pol, obs, h: int):
    """Execute the first ``h`` actions of the greedy chunk; returns (obs, ended, success)."""
    obs, _, ok, done = env.run_prefix(chunk_prefix(pol.greedy_chunk(_seen(env, pol, obs)), h))
    return obs, done, ok


def _finish_greedy(env, pol, obs, h: int) -> bool:
    done, ok = False, bool(obs["success"])
    while not (done or ok):
        obs, done, ok = _greedy_step(env, pol, obs, h)
    return ok


def rescue_table(
    suite: str,
    task: str,
    *,
    n_init: int = 10,
    K: int = 16,
    h: int = 5,
    points: str | Iterable[str | float] = ("phases", 0.25, 0.5, 0.75),
    seed: int = 0,
    max_steps: int | None = None,
    policy: str = "scripted_expert",
    scorer=None,
    camera: str = "agentview",
    height: int = 128,
    width: int = 128,
    render_quality: str = "libero",
    observation_timing: str = "fresh",
    env=None,
    ends: list | None = None,
    **policy_options,
) -> pl.DataFrame:
    """Whether best-of-K can help where greedy fails. For each of the first ``n_init`` official states the
    greedy episode at the online cadence (the first ``h`` actions of each greedy chunk, the policy's own
    sampled decode); where it fails, at the chosen replans each of the K candidate prefixes the online
    selector would sample there (same candidate seeds) is executed from an exact snapshot and followed by
    the policy's greedy decoding to the end, as a ``random`` or ``value`` episode would continue. One row per
    (state, replan): ``rescued`` = branches that end in success, ``outcomes`` per branch, the recipe
    ``phase`` its greedy prefix runs in. Replans (``points``): ``"phases"``, those whose greedy prefix enters a new
    recipe phase, and fractions of the failed episode. With a ``scorer`` (``online.scorer.ProbeScorer``),
    each branch's end observation after its prefix is rendered and scored as the value strategy scores it
    (``scores``); else physics only, no rendering (unless ``ends`` keeps them). ``ends``: a list that receives
    every branch's rendered end observation (with ``episode_seed``, ``replan``, ``candidate``) for scoring
    later, exactly as a scorer here would see it (``score_rescue_table``). ``env``: an env of ``task`` to
    reuse instead of building one (building costs seconds); its own cameras, image size and step cap then
    apply, and the caller closes it."""
    from .online.strategies import sample_candidates
    from .sim import get_task, make_env

    points = [points] if isinstance(points, str) else list(points)
    get_task(suite, task)  # an unknown name fails here, naming the valid ones
    pol = make_policy(policy, task, **policy_options)
    keeps = scorer is not None or ends is not None
    sees = keeps or getattr(pol, "reads_images", True)
    own = env is None
    if own:
        env = make_env(
            suite,
            task,
            cameras=(camera,) if sees else (),
            height=height,
            width=width,
            max_steps=max_steps,
            render_quality=render_quality,
            observation_timing=observation_timing,
        )
    elif env.spec.name != task or (env.observation_timing, env.render_quality) != (
        observation_timing,
        render_quality,
    ):
        raise ValueError(
            f"rescue_table: the env given runs {env.spec.name!r} at {env.observation_timing} timing and "
            f"{env.render_quality} rendering, not {task!r} at {observation_timing} / {render_quality}"
        )
    rows = []
    for i in range(n_init):
        t0 = time.perf_counter()
        obs, ep_seed, init = start_episode(env, pol, suite, task, seed, i)
        saved, done, ok = [(env.snapshot(), pol.save_state(), obs)], False, bool(obs["success"])
        phases = [getattr(pol, "phase", "")]
        while not (done or ok):
            obs, done, ok = _greedy_step(env, pol, obs, h)
            saved.append((env.snapshot(), pol.save_state(), obs))
            phases.append(getattr(pol, "phase", ""))
        base = {
            "task": task,
            "init_index": init,
            "episode_seed": ep_seed,
            "greedy_success": ok,
            "greedy_steps": env.t,
        }
        empty = {
            "replan": None,
            "t": None,
            "phase": None,
            "K": K,
            "rescued": None,
            "outcomes": None,
            "scores": None,
        }
        if ok:
            rows.append(base | empty)
            continue
        # the expert commits an executed prefix when asked for the next chunk: phases[r + 2] is the phase
        # after replan r's prefix, phases[r + 1] the one it starts in
        replans: set[int] = set()
        for p in points:
            if p == "phases":
                replans |= {
                    r for r in range(len(saved) - 1) if r + 2 < len(phases) and phases[r + 2] != phases[r + 1]
                }
            else:
                replans.add(min(int(float(p) * (len(saved) - 1)), len(saved) - 2))
        if not replans:
            rows.append(base | empty)
        rescued = []
        for r in sorted(replans):
            snap, state, obs_r = saved[r]
            outcomes, scores, end_obs = [], [], []
            pol.load_state(state)
            env.restore(snap, render=False)  # the replan's state (its images, where the policy reads them)
            cands = sample_candidates(
                pol, _seen(env, pol, obs_r), ep_seed, r, K, h
            )  # the online selector's K
            planned = pol.save_state()  # with every candidate's plan, as a value replan has it
            for k, cand in enumerate(cands):
                env.restore(snap, render=False)
                pol.load_state(planned)
                obs, _, ok, done = env.run_prefix(cand)
                if keeps:
                    end_obs.append({**obs, "images": env.render()})
                    if ends is not None:
                        ends.append({"episode_seed": ep_seed, "replan": r, "candidate": k, **end_obs[-1]})
                outcomes.append(bool(ok or (not done and _finish_greedy(env, pol, obs, h))))
            if scorer is not None and end_obs:
                scores = [float(v) for v in scorer.score(end_obs)[0]]
            phase = (
                phases[r + 2] if r + 2 < len(phases) else phases[r + 1]
            )  # the phase replan r's prefix runs in
            rows.append(
                base
                | {
                    "replan": r,
                    "t": r * h,
                    "phase": phase,
                    "K": K,
                    "rescued": sum(outcomes),
                    "outcomes": outcomes,
                    "scores": scores or None,
                }
            )
            rescued.append(sum(outcomes))
        log.info(
            "%s state %d: greedy failed; rescued by K=%d candidates at replans %s: %s (%.0f s)",
            task,
            init,
            K,
            sorted(replans),
            rescued,
            time.perf_counter() - t0,
        )
    if own:
        env.close()
    return pl.DataFrame(rows, infer_schema_length=None)


def rescue_summary(table: pl.DataFrame) -> str:
    """One line over a ``rescue_table``: greedy successes, and where greedy fails, the branches that succeed,
    the share of replans with at least one rescuing candidate, and those replans beyond the first by phase."""
    states = table["init_index"].n_unique()
    failed = table.filter(~pl.col("greedy_success") & pl.col("rescued").is_not_null())
    branches = int(failed["K"].sum()) if failed.height else 0
    hit = failed.filter(pl.col("rescued") > 0)
    later = hit.filter(pl.col("replan") > 0)
    by_phase = ", ".join(
        f"{p} {n}" for p, n in later.group_by("phase", maintain_order=True).len().iter_rows()
    )
    share = (
        f"{hit.height}/{failed.height} replans ({100 * hit.height / failed.height:.0f}%)"
        if failed.height
        else "0/0 replans"
    )
    return (
        f"greedy {states - table.filter(~pl.col('greedy_success'))['init_index'].n_unique()}/{states} "
        f"successes; where greedy fails, {int(failed['rescued'].sum() or 0)}/{branches} candidate branches "
        f"succeed; {share} with at least one; beyond the first replan by phase: {by_phase or 'none'}"
    )


def scorer_diagnostic(table: pl.DataFrame) -> pl.DataFrame:
    """How well the probe ranks a replan's candidates, from a scored ``rescue_table``: on replans whose branch
    outcomes are mixed, the AUC of the probe score against branch success (Mann-Whitney U / n1 n0; ties
    count half) and whether the probe's top pick succeeds, against the candidates' mean success. One row
    per such replan plus a pooled ``all`` row per task (the mean AUC, top-pick and mean success rates)."""
    from scipy.stats import mannwhitneyu

    rows = []
    for r in table.filter(pl.col("scores").is_not_null()).iter_rows(named=True):
        y, s = np.asarray(r["outcomes"], bool), np.asarray(r["scores"], float)
        if y.all() or not y.any():
            continue
        auc = float(mannwhitneyu(s[y], s[~y], alternative="two-sided").statistic) / (y.sum() * (~y).sum())
        rows.append(
            {
                "task": r["task"],
                "init_index": r["init_index"],
                "replan": r["replan"],
                "phase": r["phase"],
                "K": len(y),
                "successes": int(y.sum()),
                "auc": auc,
                "top_pick_success": bool(y[int(np.argmax(s))]),
                "mean_success": float(y.mean()),
            }
        )
    if not rows:
        return pl.DataFrame(
            schema={
                "task": pl.String,
                "init_index": pl.Int64,
                "replan": pl.Int64,
                "phase": pl.String,
                "K": pl.Int64,
                "successes": pl.Int64,
                "auc": pl.Float64,
                "top_pick_success": pl.Float64,
                "mean_success": pl.Float64,
            }
        )
    per = pl.DataFrame(rows).with_columns(pl.col("top_pick_success").cast(pl.Float64))
    pooled = (
        per.group_by("task", maintain_order=True)
        .agg(
            pl.len().alias("replans"),
            pl.col("successes").sum(),
            pl.col("auc").mean(),
            pl.col("top_pick_success").mean(),
            pl.col("mean_success").mean(),
        )
        .select(
            "task",
            pl.lit(None, pl.Int64).alias("init_index"),
            pl.col("replans").cast(pl.Int64).alias("replan"),
            pl.lit("all").alias("phase"),
            pl.lit(None, pl.Int64).alias("K"),
            pl.col("successes").cast(pl.Int64),
            "auc",
            "top_pick_success",
            "mean_success",
        )
    )
    return pl.concat(
        [per.with_columns(pl.col("K").cast(pl.Int64), pl.col("successes").cast(pl.Int64)), pooled],
        how="vertical_relaxed",
    )


def _regime_part(args: tuple) -> list[dict]:
    """One worker's share of ``regime_table``: some units of one (task, strategy), physics only."""
    from .online.job import OnlineJob, run_online_episode
    from .online.strategies import make_strategy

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
    from .online.strategies import needs_probe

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

        from .process import start_job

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
    from .online.merge import contrast, strategy_table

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


END_KEYS = ("episode_seed", "replan", "candidate")  # a stored branch end: its episode, replan and candidate


def run_rescue_branches(settings: dict, out: str, ends_out: str, threads: int = 1) -> pl.DataFrame:
    """One (family, task) branch job of the scorer diagnostic, which needs no probe: the unscored
    ``rescue_table`` (``config.diagnostic_params`` settings) at ``out`` and every branch's end observation as
    rollout-style frame rows at ``ends_out`` (``episode_seed``, ``replan``, ``candidate`` and the columns an
    online scorer can read), which ``run_scorer_diagnostic`` scores: a new probe reruns the scoring only.
    ``threads`` bounds torch's threads (a policy that runs torch), as the single scored job's scorer did."""
    import pyarrow as pa

    from .atomic import atomic_outputs
    from .online.scorer import ONLINE_COLUMNS, observation_frames
    from .sim import get_task
    from .threads import limit_torch_threads

    limit_torch_threads(threads)
    s, kept = dict(settings), []
    table = rescue_table(
        s["suite"],
        s["task"],
        n_init=s["n_init"],
        K=s["K"],
        h=s["h"],
        points=s["points"],
        seed=s["seed"],
        max_steps=s["max_steps"],
        policy=s["policy"],
        ends=kept,
        camera=s["camera"],
        height=s["height"],
        width=s["width"],
        render_quality=s["render_quality"],
        observation_timing=s["observation_timing"],
        **s["policy_options"],
    )
    log.info("%s", rescue_summary(table))
    constants = {
        "instruction": get_task(s["suite"], s["task"]).instruction,
        "suite": s["suite"],
        "task": s["task"],
    }
    frames = observation_frames(sorted(ONLINE_COLUMNS), kept, s["camera"], constants)
    keys = {k: pa.array([e[k] for e in kept], pa.int64()) for k in END_KEYS}
    ends = pa.table({**keys, **{c: frames.column(c) for c in frames.column_names}})
    meta = identity_metadata(
        {"artifact": "rescue_branches", "suite": s["suite"], "task": s["task"], "config_sha": config_sha(s)}
    )
    with atomic_outputs({"out": out, "ends": ends_out}) as tmp:
        parquet.write_table(table.to_arrow().replace_schema_metadata(meta), tmp["out"])
        parquet.write_table(ends.replace_schema_metadata(meta), tmp["ends"])
    return table


def score_rescue_table(table: pl.DataFrame, ends, scorer) -> pl.DataFrame:
    """``table`` (an unscored ``rescue_table``) with each branched replan's ``scores``: its K stored end
    observations (``ends``, ``run_rescue_branches``' frame table) scored together, as the value strategy and
    ``rescue_table``'s own scorer score a replan's candidates, so the scores are theirs bit for bit."""
    cols = list(scorer.backbone.columns)
    missing = [c for c in cols if c not in ends.column_names]
    if missing:
        raise ValueError(
            f"the probe's backbone {scorer.backbone.spec.name!r} reads {missing}, which the stored "
            f"branch ends do not have"
        )
    groups: dict[tuple[int, int], list[int]] = {}
    for i, (s, r) in enumerate(
        zip(ends.column("episode_seed").to_pylist(), ends.column("replan").to_pylist())
    ):
        groups.setdefault((s, r), []).append(i)
    order = ends.column("candidate").to_pylist()
    scores = []
    for row in table.iter_rows(named=True):
        if row["replan"] is None or not row["K"]:
            scores.append(None)
            continue
        rows = sorted(groups.get((row["episode_seed"], row["replan"]), []), key=order.__getitem__)
        if len(rows) != row["K"]:
            raise ValueError(
                f"state {row['init_index']} replan {row['replan']}: {len(rows)} stored branch ends "
                f"for K = {row['K']}"
            )
        scores.append([float(v) for v in scorer.score_frames(ends.take(rows).select(cols))[0]])
    return table.with_columns(pl.Series("scores", scores, dtype=pl.List(pl.Float64)))


def run_scorer_diagnostic(
    settings: dict,
    probe_path: str,
    branches: str,
    ends: str,
    out: str,
    threads: int = 1,
    embeddings: str | None = None,
) -> pl.DataFrame:
    """One (family, task) scoring job: ``run_rescue_branches``' table (``branches``) with every branched
    replan's candidates scored by the probe (``settings``: the probe's backbone and layer, suite, task and
    camera) from their stored end observations (``ends``), as Parquet at ``out``: one row per (state,
    replan) with each branch's outcome and probe score. ``embeddings``: the scorer's stored instruction
    embeddings (``ProbeScorer``)."""
    from .atomic import atomic_outputs
    from .online.scorer import ProbeScorer
    from .sim import get_task

    s = dict(settings)
    probe = s["probe"]
    scorer = ProbeScorer(
        probe["backbone"],
        probe["layer"],
        probe_path,
        s["suite"],
        s["task"],
        get_task(s["suite"], s["task"]).instruction,
        camera=s["camera"],
        threads=threads,
        embeddings=embeddings,
    )
    table = score_rescue_table(parquet.read_frame(branches), parquet.read_table(ends), scorer)
    branched = identity_of(parquet.schema(branches).metadata) or {}
    meta = identity_metadata(
        {
            "artifact": "scorer_diagnostic",
            "suite": s["suite"],
            "task": s["task"],
            "config_sha": config_sha(s),
            "branches_sha": branched.get("config_sha"),
            "probe": scorer.identity,
        }
    )
    with atomic_outputs({"out": out}) as tmp:
        parquet.write_table(table.to_arrow().replace_schema_metadata(meta), tmp["out"])
    return table


def diagnostic_summary(tables: dict[tuple[str, str], pl.DataFrame]) -> pl.DataFrame:
    """One row per (family, task) of scored rescue tables: greedy failures, replans branched, the share with
    at least one rescuing candidate (and beyond the first replan), and on mixed replans the mean AUC of the
    probe score against branch success, the probe's top-pick success and the candidates' mean success."""
    rows = []
    for (family, task), t in tables.items():
        branched = t.filter(pl.col("rescued").is_not_null())
        rescuing = branched.filter(pl.col("rescued") > 0)
        later = rescuing.filter(pl.col("replan") > 0)
        diag = scorer_diagnostic(t)
        pooled = diag.filter(pl.col("phase") == "all")
        p = pooled.row(0, named=True) if pooled.height else {}
        rows.append(
            {
                "family": family,
                "task": task,
                "states": t["init_index"].n_unique(),
                "greedy_failures": t.filter(~pl.col("greedy_success"))["init_index"].n_unique(),
                "replans_branched": branched.height,
                "K": int(t["K"][0]) if t.height else None,
                "replans_rescuing": rescuing.height,
                "later_replans_rescuing": later.height,
                "later_phases_rescuing": ", ".join(sorted(set(later["phase"].to_list()))),
                "mixed_replans": int(p.get("replan") or 0),
                "mean_auc": p.get("auc"),
                "top_pick_success": p.get("top_pick_success"),
                "mean_candidate_success": p.get("mean_success"),
            }
        )
    return pl.DataFrame(rows, infer_schema_length=None)
