"""The sim: the MuJoCo NAO (``dynamic``), its walk engine, and the kinematic motion model fitted to it."""

import os

# Offscreen rendering without a display (render.py); set before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
