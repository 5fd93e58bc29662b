"""torchrl_vg: ground video models to robot actions through goal-conditioned exploration.

TorchRL components for the method of Luo & Du (ICLR 2025): pixel environments, a hindsight
replay buffer, chunked random exploration, a goal-conditioned diffusion policy and video models.

Importing it changes nothing global: the env factories set up headless rendering when they build an
env (:func:`setup_headless`, which scripts that render on their own call first).

Examples:
    >>> import torchrl_vg
    >>> torchrl_vg.__version__
    '0.1.0'
"""

from __future__ import annotations

from torchrl_vg.headless import setup_headless

__version__ = "0.1.0"

__all__ = ["__version__", "setup_headless"]
