"""Waypoint recipes turned into action chunks: the engine under the scripted experts.

A recipe is a list of :class:`Phase` objects (move to a target, close the gripper, wait, ...). Planning a
chunk predicts the recipe's progress step by step; every predicted state is remembered under the action
history that leads to it (``seeds.history_key``). On the next call the observation's ``action_history`` says
which chunk's prefix was executed (the greedy one, or whichever of K samples a selector chose; candidates
that share actions but not plans stay apart), and that chunk's predicted progress is committed:
a sampled chunk that closed the gripper at a perturbed grasp point has grasped there. The committed state
then advances further on the real observation (``sync``). Calling the planner many times on one
observation is harmless. A chunk is planned by rolling a model of the OSC controller's
response forward from the observation for H steps, advancing phases inside the plan where the model says a
target is reached. The model is two first-order velocity modes fitted to measured step responses (a fast
one, 70% of the steady speed, rate 0.6 per step; a slow one, 30%, rate 0.12), steady speed
``pos_gain * 0.05 m * a`` per step: it reproduces the rise and the ~2.7x-steady-speed coast after a stop
that make open-loop five-step prefixes overshoot under a naive model.

Action convention (LIBERO OSC_POSE, world frame): ``a[:3] * 0.05 m`` delta position, ``a[3:6] * 0.5 rad``
delta axis-angle, ``a[6]`` gripper (-1 open, +1 close).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ... import seeds

Vec = np.ndarray


def rotx(th: float) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rotz(th: float) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rot_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World-frame axis-angle that takes orientation ``R`` to ``R_target``."""
    return Rotation.from_matrix(R_target @ R.T).as_rotvec()


class Perceived:
    """The scene as the expert perceives it: true poses plus a per-object error (the expert's current
    observation's error: re-drawn at every replan, see ``ScriptedExpert``)."""

    def __init__(self, scene: Any, error: Callable[[str], np.ndarray]):
        self._scene = scene
        self._error = error

    def body(self, name: str) -> Vec:
        return self._scene.body_pos(name) + self._error(name)

    def site(self, name: str) -> Vec:
        return self._scene.site_pos(name) + self._error(name)

    def geom(self, name: str) -> Vec:
        return self._scene.geom_pos(name) + self._error(name)

    def site_mat(self, name: str) -> np.ndarray:
        return self._scene.site_mat(name)

    def geom_offset(self, geom: str, body: str) -> Vec:
        """Where ``geom`` sits relative to ``body`` (world axes): the object's shape, which the expert knows
        exactly; only the object's position is perceived with error."""
        return self._scene.geom_pos(geom) - self._scene.body_pos(body)

    def qpos(self, joint: str) -> float:
        return self._scene.joint_qpos(joint)


@dataclass
class Ctx:
    """What a phase's callables see: perceived scene, (predicted) eef pose, time, and recipe anchors."""

    scene: Perceived
    eef: Vec
    R: np.ndarray
    t: int
    R0: np.ndarray
    anchor: dict[str, Any]
    vel: Vec = field(default_factory=lambda: np.zeros(6))  # eef twist (lin, ang), world frame, per step

    def body(self, name: str) -> Vec:
        return self.scene.body(name)

    def site(self, name: str) -> Vec:
        return self.scene.site(name)

    def geom(self, name: str) -> Vec:
        return self.scene.geom(name)

    def qpos(self, joint: str) -> float:
        return self.scene.qpos(joint)


Target = Callable[[Ctx], Vec]


@dataclass(frozen=True)
class Phase:
    """One step of a recipe.

    A phase with ``steps`` is timed (hold still, e.g. while the gripper closes); one with ``until`` ends
    when that predicate holds; otherwise it ends when the eef is within ``tol`` of ``target`` (and within
    ``rot_tol`` of the orientation target). Every phase gives up after ``max_steps``. ``enter`` computes
    anchors (values frozen when the phase starts, e.g. an object's offset in the hand); ``rot`` sets the
    orientation target at entry; ``grip`` sets the gripper command from this phase on. ``jitter`` scales
    the chunk-level perturbation in this phase: high where the outcome is decided (grasp points), low in
    committed motions (pulling a grasped handle), zero while holding still. ``perturb`` maps anchor names to
    per-axis standard deviations (m, at temperature 1) of a chunk's offset to that anchor (grasp and
    placement offsets): each chunk draws its own for a perceived (``sense``) anchor while it is open, and
    an anchor set only by ``enter`` gets the offset of the chunk that entered the phase; ``timing`` is the
    standard deviation of the extra steps a timed phase lasts, drawn by the chunk that enters it. These
    offsets decide outcomes: the chunk executed when a gripper event fires has fixed the grasp or placement
    point.
    A ``confirm`` phase ends only on a real observation, never inside a predicted chunk: for precise
    positioning right before a gripper event (grasp, release).

    ``sense`` computes the anchors that come from perception (where the object is), after ``enter``:
    they are re-derived from the current observation's perception at every replan, with the planning
    chunk's own draw of their ``perturb`` offsets, until a gripper event (a timed phase that sets
    ``grip``: close, release) commits them. Anchors from ``enter`` (e.g. where the hand was) stay as set.
    """

    name: str
    target: Target | None = None
    rot: Callable[[Ctx], np.ndarray] | None = None
    grip: float | None = None
    tol: float = 0.01
    rot_tol: float | None = None
    vmax: float = 1.0
    steps: int | None = None
    until: Callable[[Ctx], bool] | None = None
    enter: Callable[[Ctx], dict[str, Any]] | None = None
    max_steps: int = 60
    jitter: float = 1.0
    perturb: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    timing: float = 0.0
    confirm: bool = False
    sense: Callable[[Ctx], dict[str, Any]] | None = None

    @property
    def commits(self) -> bool:
        """A gripper event (close, release): it commits every perceived anchor before it."""
        return self.grip is not None and self.steps is not None


@dataclass
class PlanState:
    """The committed (or, during planning, predicted) progress through a recipe."""

    index: int = -1
    start_t: int = 0
    grip: float = -1.0
    R_target: np.ndarray | None = None
    hold: Vec | None = None
    anchor: dict[str, Any] = field(default_factory=dict)
    steps: int | None = None  # this entry's duration of a timed phase (perturbed by ``timing``)
    ready: bool = False  # a real observation confirmed the current phase is done; the next chunk moves on
    open: list[int] = field(default_factory=list)  # phases entered since the last gripper event

    def copy(self) -> PlanState:
        """A copy that shares nothing mutable with this one: what ``copy.deepcopy`` gives (the arrays and
        containers copied, anchors by value), at a fraction of its cost (a plan copies its state 11 times)."""
        return PlanState(
            self.index,
            self.start_t,
            self.grip,
            _copied(self.R_target),
            _copied(self.hold),
            {k: _copied(v) for k, v in self.anchor.items()},
            self.steps,
            self.ready,
            list(self.open),
        )


def _copied(v: Any) -> Any:
    """An array copied; anything else as ``copy.deepcopy`` copies it (scalars, ``None``: themselves)."""
    return v.copy() if isinstance(v, np.ndarray) else copy.deepcopy(v)


@dataclass(frozen=True)
class Gains:
    """Action law and the kinematic model used to predict within a chunk."""

    kp: float = 25.0
    kr: float = 2.0
    pos_gain: float = 0.24
    rot_gain: float = 0.22
    fast_share: float = 0.7
    fast_rate: float = 0.6
    slow_rate: float = 0.12


class _Response:
    """Two-mode velocity model of one 3-d channel (position or rotation), per control step."""

    def __init__(self, v0: Vec, g: Gains):
        self.g = g
        self.fast = g.fast_share * v0
        self.slow = (1.0 - g.fast_share) * v0

    def step(self, u: Vec) -> Vec:
        g = self.g
        self.fast = self.fast + g.fast_rate * (g.fast_share * u - self.fast)
        self.slow = self.slow + g.slow_rate * ((1.0 - g.fast_share) * u - self.slow)
        return self.fast + self.slow


class RecipeRunner:
    """Runs one recipe: commits progress on real observations and plans chunks from them."""

    def __init__(self, phases: list[Phase], gains: Gains = Gains()):
        if not phases:
            raise ValueError("a recipe needs at least one phase")
        self.phases = phases
        self.gains = gains
        self.state = PlanState()
        # history key -> (t after it, t of the observation planned from, predicted state)
        self._predicted: dict[bytes, tuple[int, int, PlanState]] = {}

    def save(self) -> tuple:
        """Committed progress and pending chunk plans, copied (``load`` puts them back)."""
        return self._copy(self.state, self._predicted)

    def load(self, saved: tuple) -> None:
        self.state, self._predicted = self._copy(*saved)

    @staticmethod
    def _copy(state: PlanState, predicted: dict) -> tuple[PlanState, dict]:
        return state.copy(), {k: (a, b, st.copy()) for k, (a, b, st) in predicted.items()}

    @property
    def finished(self) -> bool:
        return self.state.index >= len(self.phases)

    @property
    def phase_name(self) -> str:
        """The committed phase (the one the last executed action belonged to)."""
        i = self.state.index
        return self.phases[i].name if 0 <= i < len(self.phases) else ("start" if i < 0 else "done")

    def _enter(self, st: PlanState, ctx: Ctx, noise: EntryNoise | None = None) -> None:
        st.index += 1
        st.ready = False
        st.start_t = ctx.t
        st.hold = ctx.eef.copy()
        if st.R_target is None:
            st.R_target = ctx.R0.copy()
        if st.index >= len(self.phases):
            return
        ph = self.phases[st.index]
        st.open = [] if ph.commits else [*st.open, st.index]
        if ph.grip is not None:
            st.grip = ph.grip
        if ph.enter is not None:
            st.anchor.update(ph.enter(ctx))
        sensed = self._sensed(ph, ctx, self._open_perturb(st), noise) if ph.sense is not None else {}
        st.anchor.update(sensed)
        if noise is not None:  # an anchor set once at entry draws its offset once, from the entering chunk
            for key, sd in ph.perturb.items():
                if key not in sensed and key in st.anchor:
                    st.anchor[key] = st.anchor[key] + noise.offset(key, sd)
        st.steps = ph.steps
        if noise is not None:
            if ph.steps is not None and ph.timing > 0:
                st.steps = max(1, ph.steps + noise.steps(ph.timing))
        if ph.rot is not None:
            st.R_target = ph.rot(ctx)

    def _open_perturb(self, st: PlanState) -> dict[str, tuple[float, float, float]]:
        """Perturbation scales of the perceived anchors still open (later phases override earlier ones)."""
        out: dict[str, tuple[float, float, float]] = {}
        for j in st.open:
            out.update(self.phases[j].perturb)
        return out

    @staticmethod
    def _sensed(ph: Phase, ctx: Ctx, perturb: dict, noise: EntryNoise | None) -> dict[str, Any]:
        vals = ph.sense(ctx)
        if noise is not None:
            vals = {k: v + noise.offset(k, perturb[k]) if k in perturb else v for k, v in vals.items()}
        return vals

    def _reperceive(self, st: PlanState, ctx: Ctx, noise: EntryNoise | None) -> None:
        """Re-derive the open phases' perceived anchors from this observation (closed-loop perception), each
        with this chunk's draw of its perturbation."""
        ctx.anchor = st.anchor
        perturb = self._open_perturb(st)
        for j in st.open:
            ph = self.phases[j]
            if ph.sense is not None:
                st.anchor.update(self._sensed(ph, ctx, perturb, noise))

    def _target(self, st: PlanState, ctx: Ctx) -> Vec:
        ph = self.phases[st.index]
        return ph.target(ctx) if ph.target is not None else st.hold

    def _done(self, st: PlanState, ctx: Ctx, real: bool) -> bool:
        ph = self.phases[st.index]
        elapsed = ctx.t - st.start_t
        if elapsed >= ph.max_steps:
            return True
        if ph.confirm and not real:
            return False
        if st.steps is not None:
            return elapsed >= st.steps
        if ph.until is not None:
            return bool(ph.until(ctx))
        if np.linalg.norm(self._target(st, ctx) - ctx.eef) >= ph.tol:
            return False
        return ph.rot_tol is None or np.linalg.norm(rot_error(st.R_target, ctx.R)) < ph.rot_tol

    def _settle(self, st: PlanState, ctx: Ctx, noise: EntryNoise | None = None) -> None:
        """Advance a predicted state inside a plan; entries draw this chunk's perturbations."""
        ctx.anchor = st.anchor  # phase callables read the anchors of the state being advanced
        if st.index < 0 or st.ready:
            self._enter(st, ctx, noise)
        while st.index < len(self.phases) and self._done(st, ctx, real=False):
            self._enter(st, ctx, noise)

    def sync(self, ctx: Ctx, history: bytes) -> None:
        """Commit the progress of the chunk that was executed, then check the phase on the real observation.

        ``history`` is the observation's action-history key. Idempotent for the same observation; a history
        this runner did not plan commits nothing.
        """
        if history in self._predicted:
            self.state = self._predicted[history][2].copy()
        self._predicted = {k: v for k, v in self._predicted.items() if v[0] > ctx.t}
        st = self.state
        ctx.anchor = st.anchor
        if 0 <= st.index < len(self.phases) and not st.ready:
            # Only mark the phase done: the next phase is entered by the next chunk, which draws its
            # perturbations, so that every entry, even one confirmed on a real observation, is sampled.
            st.ready = self._done(st, ctx, real=True)

    def plan(
        self,
        ctx: Ctx,
        history: bytes,
        horizon: int,
        offset: Vec | None = None,
        action_noise: np.ndarray | None = None,
        noise: EntryNoise | None = None,
    ) -> np.ndarray:
        """An (horizon, 7) float32 chunk from ``ctx`` and the observation's action-history key (call ``sync``
        with the same observation first).

        ``offset`` (3,) shifts every target of the chunk and ``action_noise`` (horizon, 6) is added to the arm
        actions, both scaled by each phase's ``jitter``; ``noise`` perturbs the anchors and durations of the
        phases the chunk enters. Together: the chunk-level perturbation of ``sample_chunk``.
        """
        g = self.gains
        st = self.state.copy()
        self._reperceive(st, Ctx(ctx.scene, ctx.eef, ctx.R, ctx.t, ctx.R0, st.anchor, ctx.vel), noise)
        states: list[PlanState] = []
        eef, R, t = ctx.eef.copy(), ctx.R.copy(), ctx.t
        lin, ang = _Response(ctx.vel[:3], g), _Response(ctx.vel[3:], g)
        out = np.zeros((horizon, 7))
        for k in range(horizon):
            c = Ctx(ctx.scene, eef, R, t, ctx.R0, st.anchor)
            self._settle(st, c, noise)
            if st.index >= len(self.phases):
                a_pos, a_rot = np.clip(g.kp * (st.hold - eef), -1, 1), np.zeros(3)
            else:
                ph = self.phases[st.index]
                tgt = self._target(st, c)
                if offset is not None:
                    tgt = tgt + ph.jitter * offset
                a_pos = np.clip(g.kp * (tgt - eef), -ph.vmax, ph.vmax)
                a_rot = np.clip(g.kr * rot_error(st.R_target, R), -1, 1)
                if action_noise is not None:
                    a_pos = a_pos + ph.jitter * action_noise[k, :3]
                    a_rot = a_rot + ph.jitter * action_noise[k, 3:]
            out[k, :3], out[k, 3:6], out[k, 6] = a_pos, a_rot, st.grip
            eef = eef + lin.step(g.pos_gain * 0.05 * a_pos)
            R = Rotation.from_rotvec(ang.step(g.rot_gain * 0.5 * a_rot)).as_matrix() @ R
            t += 1
            states.append(st.copy())
        chunk = np.clip(out, -1.0, 1.0).astype(np.float32)
        # The state after executing chunk[:k + 1], keyed by that history. Two chunks planned from one
        # observation can share a prefix exactly (a jitter-free hold); the world cannot tell them apart, and
        # the first planned keeps it (value's ties go to the lowest candidate too). A plan from a later
        # observation replaces an older one.
        for k, st_k in enumerate(states):
            history = seeds.history_key(history, chunk[k])
            old = self._predicted.get(history)
            if old is None or old[1] < ctx.t:
                self._predicted[history] = (ctx.t + k + 1, ctx.t, st_k)
        return chunk


class EntryNoise:
    """Draws one chunk's perturbations (scaled by the temperature): one offset per perceived anchor, the
    same wherever the chunk uses that anchor, and the extra steps of the timed phases it enters."""

    def __init__(self, rng: np.random.Generator, temperature: float):
        self.rng = rng
        self.temperature = temperature
        self._offsets: dict[str, Vec] = {}

    def offset(self, key: str, sd: tuple[float, float, float]) -> Vec:
        if key not in self._offsets:
            self._offsets[key] = self.rng.normal(0.0, 1.0, 3) * self.temperature
        return self._offsets[key] * np.asarray(sd, float)

    def steps(self, sd: float) -> int:
        return int(round(self.rng.normal(0.0, sd * self.temperature)))
