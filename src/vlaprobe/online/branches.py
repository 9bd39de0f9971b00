"""A value replan's K simulator branches, run in this process or spread over worker processes.

Each worker owns an env of the same job and follows the live episode: it starts every episode the live
env starts (same initial state and env seed) and executes every committed prefix, so at each replan it
stands in the same exact state as the live env (checked by the executed-action history, ``action_history``).
Candidate k runs in worker ``k % n`` (worker 0 is this process) from that state and returns its end
observation, rendered; the live env commits the chosen branch by restoring its end snapshot where it ran
here, or by executing its prefix (bit-identical: snapshots are exact, physics is deterministic) and then
checking its own end observation against the worker's. Results are therefore bit-identical to the serial
loop, whatever the number of workers; a worker out of step, failed or dead breaks the pool with an error.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import multiprocessing as mp
import multiprocessing.connection
import sys
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..episodes import EpisodeJob

log = logging.getLogger(__name__)


@dataclass
class Branch:
    """One candidate prefix run from the replan state: its end observation (with images), summed reward and
    short-rollout success; ``end`` is the end snapshot where it ran in this process (else None)."""

    obs: dict[str, Any]
    reward: float
    success: bool
    end: Any = None


def _run(env, prefixes: list[np.ndarray], times: dict[str, float], snap=None) -> list[Branch]:
    """Run each prefix from the env's current state (``snap``, taken here where None; restored between them);
    the env ends at the last branch's end state. Sim and render seconds go into ``times``."""
    snap, out = env.snapshot() if snap is None else snap, []
    for i, prefix in enumerate(prefixes):
        t0 = time.perf_counter()
        if i:
            env.restore(snap, render=False)
        obs, reward, success, _ = env.run_prefix(prefix)
        t1 = time.perf_counter()
        obs["images"] = env.render()
        times["render_s"] += time.perf_counter() - t1
        times["sim_s"] += t1 - t0
        out.append(Branch(obs, float(reward), bool(success), env.snapshot()))
    return out


def _worker(conn, settings: dict[str, Any]) -> None:
    """A worker's loop: build the job's env, then answer reset / branch / commit until told to stop."""
    from ..runtime import retain_freed_memory
    from ..sim import select_backend

    retain_freed_memory()  # as its job's own process does (start_job)
    try:
        job = EpisodeJob(**settings)
        select_backend(job.render_backend)
        env = job.make_env()
        conn.send(("ready", None))
    except BaseException:
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        cmd, *args = conn.recv()
        try:
            if cmd == "stop":
                env.close()
                return
            if cmd == "reset":
                env.reset(*args)
                conn.send(("ok", env.observe(render=False)["action_history"]))
            elif cmd == "branch":
                history, prefixes = args
                if env.observe(render=False)["action_history"] != history:
                    raise RuntimeError(
                        "branch worker out of step with the live episode (action histories differ)"
                    )
                times = {"sim_s": 0.0, "render_s": 0.0}
                snap = env.snapshot()
                branches = _run(env, prefixes, times, snap)
                env.restore(snap, render=False)
                conn.send(("ok", ([(b.obs, b.reward, b.success) for b in branches], times)))
            elif cmd == "commit":
                env.run_prefix(args[0])
                conn.send(("ok", None))
        except BaseException:
            conn.send(("error", traceback.format_exc()))


@contextlib.contextmanager
def _main_not_rerun():
    """Start spawned workers without re-running this process's main script: a Snakemake ``script:`` (or any
    script without a ``__main__`` guard) would otherwise run its whole job again in every worker. The
    workers need nothing from it (their target lives in this module)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is not None:
        del main.__file__
    try:
        yield
    finally:
        if path is not None:
            main.__file__ = path


class BranchPool:
    """``workers`` processes in all (this one included) for the branches of value replans; 1 runs serially
    with no worker process. Use as a context manager: workers stop with it, or with this process."""

    def __init__(self, job=None, workers: int = 1):
        if workers < 1:
            raise ValueError(f"branch workers must be >= 1, got {workers}")
        self.workers = workers
        self._conns: list[Any] = []
        self._procs: list[mp.Process] = []
        self._episode: tuple[int, ...] | None = None  # (env token) of the episode the workers follow
        self._acks = 0  # commit replies not read yet (read before the next command that needs an answer)
        self._broken = False
        if workers > 1:
            ctx = mp.get_context("spawn")  # no fork: the parent holds GL contexts and torch threads
            settings = {
                f.name: getattr(job, f.name) for f in dataclasses.fields(EpisodeJob)
            }  # the env's settings
            try:
                with _main_not_rerun():
                    for _ in range(workers - 1):
                        parent, child = ctx.Pipe()
                        proc = ctx.Process(target=_worker, args=(child, settings), daemon=True)
                        proc.start()
                        child.close()  # the worker's end: a dead worker is then EOF here, not a hang
                        self._conns.append(parent)
                        self._procs.append(proc)
                for i in range(len(self._conns)):
                    self._recv(i)
            except BaseException:
                self.close()
                raise
            log.info("branch pool: %d worker processes beside this one", workers - 1)

    def __enter__(self) -> BranchPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the workers: a clean stop where the protocol is in step, else closing the pipes (a worker
        blocked on a reply nobody reads then fails its send and exits); stragglers are killed."""
        if not self._broken:
            try:
                self._drain()
                for conn in self._conns:
                    conn.send(("stop",))
            except (RuntimeError, OSError):
                self._broken = True
        for conn in self._conns:
            conn.close()
        deadline = time.monotonic() + 30
        for proc in self._procs:
            proc.join(timeout=max(0.0, deadline - time.monotonic()))
        for proc in self._procs:
            if proc.is_alive():
                proc.kill()
                proc.join()
        self._conns, self._procs = [], []

    def _drain(self) -> None:
        """Read the workers' replies to the last commit (sent without waiting, so that the live episode goes on
        while the workers execute it)."""
        for _ in range(self._acks):
            for i in range(len(self._conns)):
                self._recv(i)
        self._acks = 0

    def _recv(self, i: int):
        """Worker ``i``'s reply; a worker error, or a worker that died, breaks the pool."""
        conn, proc = self._conns[i], self._procs[i]
        mp.connection.wait([conn, proc.sentinel])
        try:
            status, value = conn.recv()
        except (EOFError, OSError):
            self._broken = True
            proc.join(timeout=5)
            raise RuntimeError(
                f"branch worker {i + 1} died (exit code {proc.exitcode}) before it answered"
            ) from None
        if status == "error":
            self._broken = True
            raise RuntimeError(f"branch worker {i + 1} failed:\n{value}")
        return value

    def _follow(self, env) -> None:
        """Start the live env's episode in every worker if they are not in it yet."""
        self._drain()
        if self._episode != (env.episode_token,):
            for conn in self._conns:
                conn.send(("reset", *env.episode_start))
            for i in range(len(self._conns)):
                self._recv(i)
            self._episode = (env.episode_token,)

    def branch(self, env, prefixes: list[np.ndarray]) -> tuple[list[Branch], dict[str, float]]:
        """Every prefix run from the live env's current state, in candidate order; the live env is left
        wherever its own last branch ended (``commit`` moves it to the chosen one's end)."""
        times = {"sim_s": 0.0, "render_s": 0.0}
        if not self._conns:
            return _run(env, prefixes, times), times
        t0 = time.perf_counter()
        self._follow(env)
        history = env.observe(render=False)["action_history"]
        share = {w: [k for k in range(len(prefixes)) if k % self.workers == w] for w in range(self.workers)}
        for w, conn in enumerate(self._conns, 1):
            conn.send(("branch", history, [prefixes[k] for k in share[w]]))
        out: list[Branch | None] = [None] * len(prefixes)
        self._start = env.snapshot()
        own_times = {"sim_s": 0.0, "render_s": 0.0}
        for k, b in zip(share[0], _run(env, [prefixes[k] for k in share[0]], own_times, self._start)):
            out[k] = b
        for w in range(1, self.workers):
            results, _ = self._recv(w - 1)
            for k, (obs, reward, success) in zip(share[w], results):
                out[k] = Branch(obs, reward, success)
        # the branch phase's wall time: this process's renders, the rest (its physics and the wait) as sim
        times["render_s"] = own_times["render_s"]
        times["sim_s"] = time.perf_counter() - t0 - own_times["render_s"]
        return out, times  # type: ignore[return-value]

    def commit(self, env, prefixes: list[np.ndarray], branches: list[Branch], k: int) -> tuple[Any, dict]:
        """Move the live env (and every worker) to the end of branch ``k``: (end snapshot, end observation)."""
        b = branches[k]
        for (
            conn
        ) in self._conns:  # the workers execute it while this process does (their replies are read later)
            conn.send(("commit", prefixes[k]))
        self._acks += 1 if self._conns else 0
        if b.end is None:  # it ran in a worker: execute its prefix here from the replan state
            env.restore(self._start, render=False)
            live = env.run_prefix(prefixes[k])[0]
            for key in ("t", "proprio", "object_state", "success", "action_history"):
                if not np.array_equal(np.asarray(live[key]), np.asarray(b.obs[key])):
                    self._broken = True
                    raise RuntimeError(
                        f"branch worker out of step with the live episode: {key!r} differs after "
                        f"candidate {k} (t={live['t']})"
                    )
            b.end = env.snapshot()
        return b.end, b.obs
