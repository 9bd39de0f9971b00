"""Headless rendering backends, a preflight check that fails clearly before any simulation starts, and the
render qualities (how much of MuJoCo's renderer a frame pays for)."""

from __future__ import annotations

import os
import re
import subprocess
import sys

BACKENDS = ("egl", "osmesa", "glfw")

# Render qualities: ``libero`` is LIBERO's own rendering (what the VLA checkpoints were trained on); ``fast``
# drops the floor and table reflections (which render the scene a second time) and 4x MSAA, about half the
# cost of a frame on a software GL (benchmarks/render_quality.py), for encoders that only need the scene.
RENDER_QUALITIES: dict[str, dict[str, bool]] = {
    "libero": {"reflection": True, "msaa": True},
    "fast": {"reflection": False, "msaa": False},
}


def check_render_quality(quality: str) -> None:
    if quality not in RENDER_QUALITIES:
        raise ValueError(f"unknown render quality {quality!r}; valid: {', '.join(RENDER_QUALITIES)}")


def apply_render_quality(env, quality: str) -> None:
    """Give a robosuite env (LIBERO's, under ``ControlEnv.env``) the renderer settings of ``quality``; call it
    after every reset. The scene flags go on the current offscreen context. MSAA is fixed when a context is
    made, and a LIBERO reset rebuilds the simulator and its context, so ``msaa: False`` hooks the env's
    simulator build to set ``offsamples`` before the next context exists (freeing and remaking a live
    context instead breaks the other envs' contexts in the process)."""
    import mujoco

    check_render_quality(quality)
    q = RENDER_QUALITIES[quality]
    if not q["msaa"] and not getattr(env, "_vlaprobe_no_msaa", False):
        build = env._initialize_sim

        def _initialize_sim(*args, **kwargs):
            build(*args, **kwargs)
            env.sim.model._model.vis.quality.offsamples = 0

        env._initialize_sim = _initialize_sim
        env._vlaprobe_no_msaa = True
    ctx = getattr(env.sim, "_render_context_offscreen", None)
    if ctx is not None:
        ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(q["reflection"])


class RenderBackendError(RuntimeError):
    """The configured MuJoCo rendering backend cannot create an offscreen context on this machine."""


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
            [sys.executable, "-W", "error", "-c", _PROBE], env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired as exc:
        raise RenderBackendError(f"render backend {backend!r} did not answer within {timeout:.0f} s") from exc
    if res.returncode != 0 or "ok" not in res.stdout:
        lines = (res.stderr or res.stdout).strip().splitlines()
        errors = [ln.strip() for ln in lines if re.match(r"^[\w.]+(Error|Exception|Warning)\b", ln.strip())]
        tail = errors[:1] or lines[-1:]
        hint = {
            "egl": "install Mesa's EGL (Debian: libegl1 libgl1-mesa-dri) or choose render.backend: osmesa",
            "osmesa": "install OSMesa (Debian: libosmesa6) or choose render.backend: egl",
            "glfw": "glfw needs a display (DISPLAY); on a headless machine choose render.backend: egl",
        }[backend]
        raise RenderBackendError(
            f"render backend {backend!r} is not available: {' | '.join(tail) or 'no output'}; {hint}"
        )
