"""Shared test set-up.

MuJoCo picks its OpenGL backend when it is first imported, so the headless EGL
backend must be chosen before any test module imports it.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
