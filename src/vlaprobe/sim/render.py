"""Headless rendering backends, a preflight check that fails clearly before any simulation starts, and the
render qualities (how much of MuJoCo's renderer a frame pays for)."""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

BACKENDS = ("egl", "osmesa", "glfw")

# Render qualities: ``libero`` is LIBERO's own rendering (what the VLA checkpoints were trained on); ``fast``
# drops the floor and table reflections (which render the scene a second time) and 4x MSAA, for encoders
# that only need the scene. ``lowpoly`` is ``fast`` with the purely visual meshes simplified
# (``simplify_visual_meshes``, cells of at most ``mesh_cell`` metres): a software GL's cost per frame follows
# the scene's triangle count, not the image size; physics is untouched. What each costs a frame:
# ``benchmarks/render_quality.py``.
RENDER_QUALITIES: dict[str, dict[str, Any]] = {
    "libero": {"reflection": True, "msaa": True, "mesh_cell": None},
    "fast": {"reflection": False, "msaa": False, "mesh_cell": None},
    "lowpoly": {"reflection": False, "msaa": False, "mesh_cell": 0.008},
}


def check_render_quality(quality: str) -> None:
    if quality not in RENDER_QUALITIES:
        raise ValueError(f"unknown render quality {quality!r}; valid: {', '.join(RENDER_QUALITIES)}")


def apply_render_quality(env, quality: str) -> None:
    """Give a robosuite env (LIBERO's, under ``ControlEnv.env``) the renderer settings of ``quality``; call it
    after its construction (under ``render_quality_at_build``) and after every reset. The scene flags go on
    the current offscreen context. MSAA and the meshes a context draws are fixed when the context is made,
    and a LIBERO hard reset rebuilds the simulator and its context (every reset of a ``LiberoEnv`` without
    ``soft_reset``), so those settings hook the env's simulator build and apply before the next context
    exists (freeing and remaking a live context instead breaks the other envs' contexts in the process)."""
    import mujoco

    check_render_quality(quality)
    q = RENDER_QUALITIES[quality]
    if _builds_differ(q) and not getattr(env, "_vlaprobe_build_hook", False):
        build = env._initialize_sim

        def _initialize_sim(*args, **kwargs):
            build(*args, **kwargs)
            _at_build(env.sim.model._model, q)

        env._initialize_sim = _initialize_sim
        env._vlaprobe_build_hook = True
    ctx = getattr(env.sim, "_render_context_offscreen", None)
    if ctx is not None:
        ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(q["reflection"])


@contextmanager
def render_quality_at_build(quality: str) -> Iterator[None]:
    """Every robosuite simulator built inside the block (an env's constructor builds one, and its reset makes
    the render context) gets ``quality``'s build-time settings, MSAA and meshes, as the hook of
    ``apply_render_quality`` gives a rebuild: so an env's first reset need not rebuild to get them. Patches
    robosuite's ``MujocoEnv._initialize_sim`` for the block only (single-threaded construction)."""
    from robosuite.environments.base import MujocoEnv

    check_render_quality(quality)
    q = RENDER_QUALITIES[quality]
    if not _builds_differ(q):
        yield
        return
    build = MujocoEnv.__dict__["_initialize_sim"]

    def _initialize_sim(self, *args, **kwargs):
        build(self, *args, **kwargs)
        _at_build(self.sim.model._model, q)

    MujocoEnv._initialize_sim = _initialize_sim
    try:
        yield
    finally:
        MujocoEnv._initialize_sim = build


def _builds_differ(q: dict[str, Any]) -> bool:
    """Whether a quality changes the model before its render context is made (MSAA off, meshes simplified)."""
    return not q["msaa"] or bool(q["mesh_cell"])


def _at_build(model, q: dict[str, Any]) -> None:
    """A quality's build-time settings on a freshly compiled MjModel (before any render context of it)."""
    if not q["msaa"]:
        model.vis.quality.offsamples = 0
    if q["mesh_cell"]:
        simplify_visual_meshes(model, q["mesh_cell"])


# Simplified faces per (mesh vertices, faces, cell): every LIBERO hard reset rebuilds the same meshes.
_SIMPLIFIED: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}


def simplify_visual_meshes(model, cell: float) -> int:
    """Vertex-cluster, in place, the meshes of ``model`` that only non-colliding geoms use; returns the
    triangles left in those meshes.

    Each mesh's vertices are binned on a grid of ``min(cell, smallest extent / 4)`` (so thin meshes such as
    a plate keep their two sides); every vertex moves to its cell's first vertex, triangles that collapse or
    turn over are dropped, as are repeats of one triangle with the same orientation. Kept triangles keep their own
    normals and texture coordinates, and no vertex moves in the model itself: only ``mesh_face``,
    ``mesh_facenormal``, ``mesh_facetexcoord`` and ``mesh_facenum`` change, which the physics never reads
    for a geom that never collides (its mass and inertia were compiled from the full mesh). Ray casts
    (``mj_ray``, rangefinders, ``mjv_select``) would: their bounding-volume trees keep the old face indices,
    so they are wrong on these geoms (nothing in LIBERO or robosuite casts rays). Call it before a render
    context is made from the model: the context uploads the meshes once.
    """
    import mujoco

    if not cell > 0:
        raise ValueError(f"mesh cell must be positive, got {cell}")
    physical = set(model.pair_geom1.tolist()) | set(model.pair_geom2.tolist())
    users: dict[int, list[int]] = {}
    for g in np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH):
        users.setdefault(int(model.geom_dataid[g]), []).append(int(g))
    left = 0
    for mid, geoms in users.items():
        if any(model.geom_contype[g] or model.geom_conaffinity[g] or g in physical for g in geoms):
            continue
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        verts, faces = model.mesh_vert[va : va + vn], model.mesh_face[fa : fa + fn]
        key = hashlib.blake2b(verts.tobytes() + faces.tobytes() + np.float64(cell).tobytes()).digest()
        if key not in _SIMPLIFIED:
            _SIMPLIFIED[key] = _cluster(verts, faces, cell)
        keep, new = _SIMPLIFIED[key]
        k = len(keep)
        model.mesh_facenormal[fa : fa + k] = model.mesh_facenormal[fa + keep]  # gathers copy before writing
        model.mesh_facetexcoord[fa : fa + k] = model.mesh_facetexcoord[fa + keep]
        model.mesh_face[fa : fa + k] = new
        model.mesh_facenum[mid] = k
        left += k
    return left


def _cluster(verts: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the kept faces, their vertex indices after clustering); see ``simplify_visual_meshes``."""
    lo = verts.min(axis=0)
    ext = verts.max(axis=0) - lo
    thick = ext[ext > 0]  # a flat mesh's thinnest side is its smaller in-plane extent
    # at least cell / 1000, so that the cell index below fits in int64 for any mesh under a kilometre
    size = max(min(cell, float(thick.min()) / 4) if thick.size else cell, cell / 1000)
    q = np.floor((verts - lo) / size).astype(np.int64)
    dims = q.max(axis=0) + 1
    _, first, inverse = np.unique(
        (q[:, 0] * dims[1] + q[:, 1]) * dims[2] + q[:, 2], return_index=True, return_inverse=True
    )
    f = first[inverse.reshape(-1)][faces]
    v = verts.astype(np.float64)
    before = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    after = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    live = np.flatnonzero(np.einsum("ij,ij->i", before, after) > 0)  # neither collapsed nor turned over
    f = f[live]
    roll = np.argmin(f, axis=1)  # the same triangle and orientation starts at its smallest vertex
    canon = np.take_along_axis(f, (roll[:, None] + np.arange(3)) % 3, axis=1)
    _, once = np.unique(canon, axis=0, return_index=True)
    once.sort()
    return live[once], f[once].astype(faces.dtype)


class RenderBackendError(RuntimeError):
    """The configured MuJoCo rendering backend cannot create an offscreen context on this machine."""


def guard_render_context_finalizer() -> None:
    """Make robosuite's render contexts free their GL objects in their own GL context, once per process.

    ``MjRenderContext.__del__`` frees its ``MjrContext`` (textures, meshes, framebuffers) in whatever GL
    context is current when the Python object dies: an env dropped without ``close()`` then deletes the
    objects of the same ids in the live env's context, and that env's next frames come out wrong (measured:
    a mean pixel change of 90-115/255). The finalizer here makes the dying context current first, frees
    there, and makes current again the context ``make_current`` made current last (a collection can run in
    the middle of another env's render), under every backend. Where the dying context cannot be made
    current (at interpreter exit), its ``MjrContext`` is left alone rather than freed in another context."""
    from robosuite.utils.binding_utils import MjRenderContext

    if getattr(MjRenderContext.__del__, "_vlaprobe_guard", False):
        return

    def __del__(self) -> None:  # robosuite's own __del__, in the dying context, then the live one back
        gl = getattr(self, "gl_ctx", None)
        try:
            gl.make_current()
            own = True
        except Exception:
            own = False
        try:
            if own:
                self.con.free()
            if gl is not None:
                gl.free()
        except Exception:
            pass
        finally:
            live = _LIVE() if _LIVE is not None else None
            if live is not None and live is not gl:
                try:
                    live.make_current()
                except Exception:
                    pass

    __del__._vlaprobe_guard = True
    MjRenderContext.__del__ = __del__


_LIVE: Any = None  # weak reference to the GL context ``make_current`` made current last


def make_current(gl_ctx: Any) -> None:
    """Make a robosuite GL context current and remember it: the guarded finalizer puts it back."""
    import weakref

    global _LIVE
    gl_ctx.make_current()
    _LIVE = weakref.ref(gl_ctx)


def select_backend(backend: str) -> None:
    """Set ``MUJOCO_GL`` for this process; must happen before MuJoCo is imported to take effect."""
    if backend not in BACKENDS:
        raise RenderBackendError(f"unknown render backend {backend!r}; valid backends: {', '.join(BACKENDS)}")
    current = os.environ.get("MUJOCO_GL")
    if "mujoco" in sys.modules and current not in (None, backend):
        raise RenderBackendError(
            f"MuJoCo was already imported with MUJOCO_GL={current!r}; cannot switch to {backend!r} in-process"
        )
    os.environ["MUJOCO_GL"] = backend


# Build a real MuJoCo render context and read pixels back: a context that silently failed to initialise
# (glfw without a display only warns) fails here. Warnings are errors in the child for the same reason.
_PROBE = """
import mujoco, numpy as np
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="0.1"/></worldbody></mujoco>')
d = mujoco.MjData(m)
gl = mujoco.GLContext(16, 16)
gl.make_current()
con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_150)
mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
rgb = np.zeros((16, 16, 3), np.uint8)
mujoco.mjr_readPixels(rgb, None, mujoco.MjrRect(0, 0, 16, 16), con)
con.free(); gl.free()
print("ok")
"""


def check_backend(backend: str, timeout: float = 60.0) -> None:
    """Create a 16x16 offscreen GL context with ``backend`` in a child process; raise with advice if it fails.

    A child process keeps a failed backend from poisoning this one (MuJoCo binds its GL library at import).
    """
    if backend not in BACKENDS:
        raise RenderBackendError(f"unknown render backend {backend!r}; valid backends: {', '.join(BACKENDS)}")
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend in ("egl", "osmesa"):
        env["PYOPENGL_PLATFORM"] = backend
    try:
        res = subprocess.run(
            [sys.executable, "-W", "error", "-c", _PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired as exc:
        raise RenderBackendError(f"render backend {backend!r} did not answer within {timeout:.0f} s") from exc
    if res.returncode != 0 or "ok" not in res.stdout:
        lines = (res.stderr or res.stdout).strip().splitlines()
        errors = [ln.strip() for ln in lines if re.match(r"^[\w.]+(Error|Exception|Warning)\b", ln.strip())]
        tail = errors[:1] or lines[-1:]
        hint = {
            "egl": "install Mesa's EGL (Debian: libegl1 libgl1-mesa-dri) or choose sim.render_backend: osmesa",
            "osmesa": "install OSMesa (Debian: libosmesa6) or choose sim.render_backend: egl",
            "glfw": "glfw needs a display (DISPLAY); on a headless machine choose sim.render_backend: egl",
        }[backend]
        raise RenderBackendError(
            f"render backend {backend!r} is not available: {' | '.join(tail) or 'no output'}; {hint}"
        )
