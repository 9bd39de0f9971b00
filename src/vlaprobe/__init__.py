"""vlaprobe: what does a frozen robot policy already know about success, and can it choose better actions?

Importing the package sets ``MUJOCO_GL=egl`` when unset, so that headless rendering works on a machine
without a display (it must be set before MuJoCo is first imported).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
