"""Rescue branches: where greedy fails, how many of the K candidates of a replan lead to success when the
policy's own greedy decode continues them (``rescue_table``), and the branch job of the scorer diagnostic,
which keeps every branch's end observation for scoring (``run_rescue_branches``). Physics only, unless the
branch ends are kept."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable

import polars as pl

from ..episodes import start_episode
from ..policies import chunk_prefix, make_policy
from ..storage import parquet
from ..storage.identity import config_sha, identity_metadata

log = logging.getLogger(__name__)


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
    min_mixed: int | None = None,
    max_branches: int | None = None,
    journal: StateJournal | None = None,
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
    apply, and the caller closes it.

    Growth: with ``min_mixed`` and/or ``max_branches``, ``n_init`` is the most states tried; states are
    added in order until ``min_mixed`` replans with mixed branch outcomes are in, or ``max_branches``
    candidate branches have run (``stop_reason`` says which). ``journal`` keeps each finished state's rows
    (and stored ends) so that a job that dies resumes after its last finished state."""
    from ..sim import get_task, make_env

    points = [points] if isinstance(points, str) else list(points)
    get_task(suite, task)  # an unknown name fails here, naming the valid ones
    pol = make_policy(policy, task, **policy_options)
    keeps = scorer is not None or ends is not None or journal is not None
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
    rows: list[dict] = []
    mixed = branches = 0
    for i in range(n_init):
        done = journal.state(i) if journal is not None else None
        if done is None:
            state_rows, state_ends = _rescue_state(
                env, pol, suite, task, i, K=K, h=h, points=points, seed=seed, scorer=scorer, keeps=keeps
            )
            if journal is not None:
                journal.write(i, state_rows, state_ends)
        else:
            state_rows, state_ends = done
        rows += state_rows
        if ends is not None and journal is None:  # with a journal, the ends are the journal's
            ends += state_ends
        mixed += sum(1 for r in state_rows if r["rescued"] is not None and 0 < r["rescued"] < r["K"])
        branches += sum(r["K"] for r in state_rows if r["rescued"] is not None)
        stop = stop_reason(i + 1, mixed, branches, n_init, min_mixed, max_branches)
        if min_mixed is not None or max_branches is not None:
            log.info(
                "%s: %d states, %d mixed replans%s, %d branches%s",
                task,
                i + 1,
                mixed,
                f" of {min_mixed}" if min_mixed is not None else "",
                branches,
                f" of {max_branches}" if max_branches is not None else "",
            )
        if stop:
            break
    if own:
        env.close()
    return pl.DataFrame(rows, schema=RESCUE_SCHEMA)


RESCUE_SCHEMA = {  # one row per (state, replan) of a rescue table; replan and its branches null where none
    "task": pl.String,
    "init_index": pl.Int64,
    "episode_seed": pl.Int64,
    "greedy_success": pl.Boolean,
    "greedy_steps": pl.Int64,
    "replan": pl.Int64,
    "t": pl.Int64,
    "phase": pl.String,
    "K": pl.Int64,
    "rescued": pl.Int64,
    "outcomes": pl.List(pl.Boolean),
    "scores": pl.List(pl.Float64),
}


def stop_reason(
    states: int,
    mixed: int,
    branches: int,
    max_states: int,
    min_mixed: int | None = None,
    max_branches: int | None = None,
) -> str | None:
    """Why a rescue table stops after ``states`` states with ``mixed`` mixed replans and ``branches``
    candidate branches run: ``"target"`` (``min_mixed`` reached), ``"budget"`` (``max_branches`` spent),
    ``"states"`` (all ``max_states`` tried); None while it goes on."""
    if min_mixed is not None and mixed >= min_mixed:
        return "target"
    if max_branches is not None and branches >= max_branches:
        return "budget"
    return "states" if states >= max_states else None


def _rescue_state(env, pol, suite, task, i, *, K, h, points, seed, scorer, keeps):
    """One state of ``rescue_table``: its rows and (where ``keeps``) its branches' end observations."""
    from .strategies import sample_candidates

    rows, ends = [], []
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
        return rows, ends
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
        cands = sample_candidates(pol, _seen(env, pol, obs_r), ep_seed, r, K, h)  # the online selector's K
        planned = pol.save_state()  # with every candidate's plan, as a value replan has it
        for k, cand in enumerate(cands):
            env.restore(snap, render=False)
            pol.load_state(planned)
            obs, _, ok, done = env.run_prefix(cand)
            if keeps:
                end_obs.append({**obs, "images": env.render()})
                ends.append({"episode_seed": ep_seed, "replan": r, "candidate": k, **end_obs[-1]})
            outcomes.append(bool(ok or (not done and _finish_greedy(env, pol, obs, h))))
        if scorer is not None and end_obs:
            scores = [float(v) for v in scorer.score(end_obs)[0]]
        phase = phases[r + 2] if r + 2 < len(phases) else phases[r + 1]  # the phase replan r's prefix runs in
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
    return rows, ends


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


END_KEYS = ("episode_seed", "replan", "candidate")  # a stored branch end: its episode, replan and candidate


class StateJournal:
    """The finished states of one rescue-branch job, beside its two outputs (``storage.journal``): each
    state's rows and its branches' stored ends, so that a job that dies resumes after its last finished
    state; another config's journal is refused, naming the directory to remove."""

    def __init__(self, out: str, ends_out: str, fingerprint: str, frames):
        from ..storage.journal import EpisodeJournal

        self.frames = frames  # list of end observations -> their frame table
        self.rows = EpisodeJournal(out, fingerprint)
        try:
            self.ends = EpisodeJournal(ends_out, fingerprint)
        except BaseException:
            self.rows.close()
            raise

    def state(self, i: int) -> tuple[list[dict], None] | None:
        """State ``i``'s rows if it is journaled (its ends stay in the journal), else None."""
        if i not in self.rows.done():
            return None
        return pl.from_arrow(self.rows.read(i)).to_dicts(), None

    def write(self, i: int, rows: list[dict], ends: list[dict]) -> None:
        self.ends.write(i, self.frames(ends))  # the ends first: a journaled row means its ends are in
        self.rows.write(i, pl.DataFrame(rows, schema=RESCUE_SCHEMA).to_arrow())

    def ends_table(self, states: int):
        """The stored ends of the first ``states`` states, in state order."""
        import pyarrow as pa

        return pa.concat_tables([self.ends.read(i) for i in range(states)])

    def remove(self) -> None:
        """Delete both journals (once the outputs are written)."""
        import shutil

        for j in (self.rows, self.ends):
            shutil.rmtree(j.dir, ignore_errors=True)

    def close(self) -> None:
        self.rows.close()
        self.ends.close()


def run_rescue_branches(settings: dict, out: str, ends_out: str, threads: int = 1) -> pl.DataFrame:
    """One (family, task) branch job of the scorer diagnostic, which needs no probe: the unscored
    ``rescue_table`` (``config.diagnostic_params`` settings) at ``out`` and every branch's end observation as
    rollout-style frame rows at ``ends_out`` (``episode_seed``, ``replan``, ``candidate`` and the columns an
    online scorer can read), which ``run_scorer_diagnostic`` scores: a new probe reruns the scoring only.
    ``threads`` bounds torch's threads (a policy that runs torch), as the single scored job's scorer did."""
    import pyarrow as pa

    from ..runtime import limit_torch_threads
    from ..sim import get_task
    from ..storage.atomic import atomic_outputs
    from .scorer import ONLINE_COLUMNS, observation_frames

    limit_torch_threads(threads)
    s = dict(settings)
    constants = {
        "instruction": get_task(s["suite"], s["task"]).instruction,
        "suite": s["suite"],
        "task": s["task"],
    }

    def frames(kept: list[dict]) -> pa.Table:
        obs = observation_frames(sorted(ONLINE_COLUMNS), kept, s["camera"], constants)
        keys = {k: pa.array([e[k] for e in kept], pa.int64()) for k in END_KEYS}
        return pa.table({**keys, **{c: obs.column(c) for c in obs.column_names}})

    # the states a job runs depend on its settings but not on where it stops: a killed job's journal is
    # resumed by a rerun with a larger target or budget (a finished job's journal is gone with its outputs)
    growth = ("n_init", "min_mixed", "max_branches")
    journal = StateJournal(out, ends_out, config_sha({k: v for k, v in s.items() if k not in growth}), frames)
    try:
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
            journal=journal,
            min_mixed=s.get("min_mixed"),
            max_branches=s.get("max_branches"),
            camera=s["camera"],
            height=s["height"],
            width=s["width"],
            render_quality=s["render_quality"],
            observation_timing=s["observation_timing"],
            **s["policy_options"],
        )
        log.info("%s", rescue_summary(table))
        ends = journal.ends_table(table["episode_seed"].n_unique())  # one episode seed per state
        meta = identity_metadata(
            {
                "artifact": "rescue_branches",
                "suite": s["suite"],
                "task": s["task"],
                "config_sha": config_sha(s),
            }
        )
        with atomic_outputs({"out": out, "ends": ends_out}) as tmp:
            parquet.write_table(table.to_arrow().replace_schema_metadata(meta), tmp["out"])
            parquet.write_table(ends.replace_schema_metadata(meta), tmp["ends"])
        journal.remove()
    finally:
        journal.close()
    return table
