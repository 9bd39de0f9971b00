"""Headless rendering backends and a preflight check that fails clearly before any simulation starts."""

from __future__ import annotations

import os
import re
import subprocess
import sys

BACKENDS = ("egl", "osmesa", "glfw")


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
