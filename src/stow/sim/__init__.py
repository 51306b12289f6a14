"""Synthetic data: objects, scenes, physics, rendering and the dataset generator."""

import os

# Offscreen rendering without a display: EGL runs on Mesa's llvmpipe when there is no GPU. This must
# be set before MuJoCo is first imported; a user's own MUJOCO_GL (osmesa, egl on a GPU) wins.
os.environ.setdefault("MUJOCO_GL", "egl")
