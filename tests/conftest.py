import gc

import pytest
import torch

import torchrl_vg

# the env factories set up headless rendering themselves; the tests that build MuJoCo or pyglet
# contexts by hand need it before anything loads them
torchrl_vg.setup_headless()


@pytest.fixture(autouse=True)
def _small_threads():
    torch.set_num_threads(1)
    yield
    gc.collect()
