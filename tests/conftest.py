import gc

import pytest
import torch

import torchrl_vg  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)


@pytest.fixture(autouse=True)
def _small_threads():
    torch.set_num_threads(1)
    yield
    gc.collect()
