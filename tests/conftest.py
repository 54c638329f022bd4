import os

# Offscreen rendering: the GL backend must be chosen before MuJoCo is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
