"""The recipe planner: chunks commit the progress of the chunk that was executed, noise sits at entries."""

from __future__ import annotations

import numpy as np

from vlaprobe.policies.scripted.planner import Ctx, EntryNoise, Perceived, Phase, RecipeRunner


class StaticScene:
    """A scene whose bodies do not move (the planner only reads poses)."""

    def body_pos(self, name):
        return np.array([0.1, 0.0, 1.0])


def ctx_at(t, eef, anchor=None):
    scene = Perceived(StaticScene(), lambda name: np.zeros(3))
    return Ctx(scene, np.asarray(eef, float), np.eye(3), t, np.eye(3), anchor or {})


def recipe():
    return [
        Phase("reach", target=lambda c: c.anchor["goal"], enter=lambda c: {"goal": c.body("box")}, tol=0.01,
              perturb={"goal": (0.01, 0.01, 0.0)}),
        Phase("close", grip=1.0, steps=6, jitter=0.0, timing=2.0),
        Phase("lift", target=lambda c: c.anchor["goal"] + [0, 0, 0.1], tol=0.01),
    ]


def test_executed_sample_is_committed():
    runner = RecipeRunner(recipe())
    start = ctx_at(0, [0.095, 0.0, 1.0])  # 5 mm from the box: "reach" completes inside the first chunk
    runner.sync(start, None)
    chunks = [runner.plan(start, 10, noise=EntryNoise(np.random.default_rng(k), 1.0)) for k in range(4)]
    assert len({c.tobytes() for c in chunks}) == 4  # entry perturbations differ between samples
    chosen = chunks[2]
    # The selector executed 5 actions of sample 2; the observation then reports its last action.
    runner.sync(ctx_at(5, [0.1, 0.0, 1.0]), chosen[4])
    predicted = runner._predicted  # noqa: SLF001 - the test checks the committed state itself
    assert all(k[0] > 5 for k in predicted)
    again = RecipeRunner(recipe())
    again.sync(start, None)
    replay = again.plan(start, 10, noise=EntryNoise(np.random.default_rng(2), 1.0))
    assert np.array_equal(replay, chosen)
    assert runner.state.anchor["goal"].tolist() == again._predicted[(5, chosen[4].tobytes())].anchor["goal"].tolist()


def test_unknown_last_action_commits_nothing_and_sync_is_idempotent():
    runner = RecipeRunner(recipe())
    c0 = ctx_at(0, [0.0, 0.0, 1.0])
    runner.sync(c0, None)
    assert runner.phase_name == "start"
    runner.plan(c0, 10, noise=EntryNoise(np.random.default_rng(0), 1.0))
    before = (runner.state.index, runner.state.start_t)
    c5 = ctx_at(5, [0.05, 0.0, 1.0])
    runner.sync(c5, np.ones(7, np.float32))  # not an action this runner planned
    runner.sync(c5, np.ones(7, np.float32))
    assert (runner.state.index, runner.state.start_t) == before


def test_confirm_phases_end_only_on_real_observations():
    phases = [Phase("place", target=lambda c: np.array([0.0, 0.0, 1.0]), tol=0.02, confirm=True),
              Phase("release", grip=-1.0, steps=3)]
    runner = RecipeRunner(phases)
    c0 = ctx_at(0, [0.0, 0.0, 1.005])  # already within tolerance, but no real observation confirmed it
    runner.sync(c0, None)
    chunk = runner.plan(c0, 6)
    assert all(runner._predicted[(k + 1, chunk[k].tobytes())].index == 0 for k in range(6))
    runner.sync(ctx_at(1, [0.0, 0.0, 1.005]), chunk[0])
    assert runner.phase_name == "place" and runner.state.ready
    nxt = runner.plan(ctx_at(1, [0.0, 0.0, 1.005]), 4)
    assert runner.phases[runner.state.index + 1].name == "release"
    assert runner._predicted[(2, nxt[0].tobytes())].index == 1  # the next chunk enters "release"

    far = RecipeRunner(phases)
    c = ctx_at(0, [0.0, 0.0, 1.03])
    far.sync(c, None)
    chunk = far.plan(c, 10)
    assert all(far._predicted[(k + 1, chunk[k].tobytes())].index == 0 for k in range(10))


def test_greedy_plans_draw_no_entry_noise():
    a, b = RecipeRunner(recipe()), RecipeRunner(recipe())
    c = ctx_at(0, [0.0, 0.0, 1.0])
    a.sync(c, None)
    b.sync(c, None)
    assert np.array_equal(a.plan(c, 10), b.plan(c, 10))
