"""The recipe planner: chunks commit the progress of the chunk that was executed, noise sits at entries."""

from __future__ import annotations

import numpy as np
import pytest

from vlaprobe import seeds
from vlaprobe.policies.scripted.planner import Ctx, EntryNoise, Perceived, Phase, RecipeRunner

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run

START = b""  # the action-history key at reset


def history(actions, start=START):
    """The history key after executing ``actions`` from ``start``, as the env reports it."""
    for a in actions:
        start = seeds.history_key(start, a)
    return start


def predicted(runner, actions, start=START):
    return runner._predicted[history(actions, start)][2]  # noqa: SLF001 - the tests check predicted states


class StaticScene:
    """A scene whose bodies do not move (the planner only reads poses)."""

    def body_pos(self, name):
        return np.array([0.1, 0.0, 1.0])


def ctx_at(t, eef, anchor=None):
    scene = Perceived(StaticScene(), lambda name: np.zeros(3))
    return Ctx(scene, np.asarray(eef, float), np.eye(3), t, np.eye(3), anchor or {})


def recipe():
    return [
        Phase(
            "reach",
            target=lambda c: c.anchor["goal"],
            enter=lambda c: {"goal": c.body("box")},
            tol=0.01,
            perturb={"goal": (0.01, 0.01, 0.0)},
        ),
        Phase("close", grip=1.0, steps=6, jitter=0.0, timing=2.0),
        Phase("lift", target=lambda c: c.anchor["goal"] + [0, 0, 0.1], tol=0.01),
    ]


def test_executed_sample_is_committed():
    runner = RecipeRunner(recipe())
    start = ctx_at(0, [0.095, 0.0, 1.0])  # 5 mm from the box: "reach" completes inside the first chunk
    runner.sync(start, START)
    chunks = [
        runner.plan(start, START, 10, noise=EntryNoise(np.random.default_rng(k), 1.0)) for k in range(4)
    ]
    assert len({c.tobytes() for c in chunks}) == 4  # entry perturbations differ between samples
    chosen = chunks[2]
    # The selector executed 5 actions of sample 2; the observation then reports that history.
    runner.sync(ctx_at(5, [0.1, 0.0, 1.0]), history(chosen[:5]))
    assert all(t > 5 for t, _, _ in runner._predicted.values())  # noqa: SLF001
    again = RecipeRunner(recipe())
    again.sync(start, START)
    replay = again.plan(start, START, 10, noise=EntryNoise(np.random.default_rng(2), 1.0))
    assert np.array_equal(replay, chosen)
    assert runner.state.anchor["goal"].tolist() == predicted(again, chosen[:5]).anchor["goal"].tolist()


def test_unknown_history_commits_nothing_and_sync_is_idempotent():
    runner = RecipeRunner(recipe())
    c0 = ctx_at(0, [0.0, 0.0, 1.0])
    runner.sync(c0, START)
    assert runner.phase_name == "start"
    runner.plan(c0, START, 10, noise=EntryNoise(np.random.default_rng(0), 1.0))
    before = (runner.state.index, runner.state.start_t)
    c5 = ctx_at(5, [0.05, 0.0, 1.0])
    unplanned = history([np.ones(7, np.float32)] * 5)  # not actions this runner planned
    runner.sync(c5, unplanned)
    runner.sync(c5, unplanned)
    assert (runner.state.index, runner.state.start_t) == before


def test_confirm_phases_end_only_on_real_observations():
    phases = [
        Phase("place", target=lambda c: np.array([0.0, 0.0, 1.0]), tol=0.02, confirm=True),
        Phase("release", grip=-1.0, steps=3),
    ]
    runner = RecipeRunner(phases)
    c0 = ctx_at(0, [0.0, 0.0, 1.005])  # already within tolerance, but no real observation confirmed it
    runner.sync(c0, START)
    chunk = runner.plan(c0, START, 6)
    assert all(predicted(runner, chunk[: k + 1]).index == 0 for k in range(6))
    h1 = history(chunk[:1])
    runner.sync(ctx_at(1, [0.0, 0.0, 1.005]), h1)
    assert runner.phase_name == "place" and runner.state.ready
    nxt = runner.plan(ctx_at(1, [0.0, 0.0, 1.005]), h1, 4)
    assert runner.phases[runner.state.index + 1].name == "release"
    assert predicted(runner, nxt[:1], h1).index == 1  # the next chunk enters "release"

    far = RecipeRunner(phases)
    c = ctx_at(0, [0.0, 0.0, 1.03])
    far.sync(c, START)
    chunk = far.plan(c, START, 10)
    assert all(predicted(far, chunk[: k + 1]).index == 0 for k in range(10))


def test_greedy_plans_draw_no_entry_noise():
    a, b = RecipeRunner(recipe()), RecipeRunner(recipe())
    c = ctx_at(0, [0.0, 0.0, 1.0])
    a.sync(c, START)
    b.sync(c, START)
    assert np.array_equal(a.plan(c, START, 10), b.plan(c, START, 10))


def test_chunks_that_end_alike_commit_their_own_plan():
    """Candidates whose histories differ but whose last actions coincide (a still, jitter-free hold) each
    commit their own predicted state; identical histories keep the first planned chunk's."""
    phases = [
        Phase("wiggle", target=lambda c: np.array([0.0, 0.0, 1.0]), steps=2),
        Phase("close", grip=1.0, steps=6, timing=3.0, jitter=0.0, vmax=0.0),
        Phase("lift", target=lambda c: np.array([0.0, 0.0, 1.1])),
    ]
    c0 = ctx_at(0, [0.0, 0.0, 1.0])
    runner = RecipeRunner(phases)
    runner.sync(c0, START)
    chunks, steps = [], []
    for k in range(24):
        rng = np.random.default_rng(k)
        noise = np.zeros((10, 6))
        noise[:, :3] = rng.normal(0, 0.05, (10, 3))  # position noise only: the hold's rotation stays still
        chunk = runner.plan(c0, START, 10, action_noise=noise, noise=EntryNoise(rng, 1.0))
        if (
            chunk[4].tobytes() == np.array([0, 0, 0, 0, 0, 0, 1], np.float32).tobytes()
        ):  # a still hold (no -0.0)
            chunks.append(chunk)
            steps.append(predicted(runner, chunk[:5]).steps)
    assert len({c[:5].tobytes() for c in chunks}) == len(chunks) >= 3 and len(set(steps)) > 1
    saved = runner.save()
    for chunk, n in zip(chunks, steps):
        runner.load(saved)
        runner.sync(ctx_at(5, [0.0, 0.0, 1.0]), history(chunk[:5]))
        assert runner.phase_name == "close" and runner.state.steps == n

    phases[1] = Phase(
        "close", grip=1.0, steps=6, timing=1.0, jitter=0.0, vmax=0.0
    )  # never under 3 steps here

    def plan_alone(k):  # chunk k's prefix and its own hidden close duration, planned by a fresh runner
        alone = RecipeRunner(phases)
        alone.sync(c0, START)
        chunk = alone.plan(c0, START, 10, noise=EntryNoise(np.random.default_rng(k), 1.0))
        return chunk[:5], predicted(alone, chunk[:5]).steps

    own = [plan_alone(k) for k in range(11)]  # no action noise: identical prefixes, differing durations
    assert len({p.tobytes() for p, _ in own}) == 1 and own[0][1] != own[-1][1]  # first and last plans differ
    twin = RecipeRunner(phases)
    twin.sync(c0, START)
    for k in range(11):
        twin.plan(c0, START, 10, noise=EntryNoise(np.random.default_rng(k), 1.0))
    assert predicted(twin, own[0][0]).steps == own[0][1]  # the first planned keeps the shared history
