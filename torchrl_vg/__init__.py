"""torchrl_vg: ground video models to robot actions through goal-conditioned exploration.

TorchRL components for the method of Luo & Du (ICLR 2025): pixel environments, a hindsight
replay buffer, chunked random exploration, a goal-conditioned diffusion policy and video models.

Examples:
    >>> import torchrl_vg
    >>> torchrl_vg.__version__
    '0.1.0'
"""

from __future__ import annotations

import os

# Headless rendering by default. MuJoCo reads MUJOCO_GL once, when it is first imported, so this
# has to happen before anything imports mujoco; a user's own choice is kept.
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"].lower() in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"].lower())

__version__ = "0.1.0"
