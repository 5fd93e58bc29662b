import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_vg.modules import ChunkedDiffusionActor, GoalAugmentation
from torchrl_vg.modules.goal_augmentation import parse_goal_augment
from torchrl_vg.objectives import ChunkedDiffusionLoss


def _frames(n=16, size=32, seed=0):
    return torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, generator=torch.Generator().manual_seed(seed))


def test_parse_names_kinds_and_refuses_unknown_ones():
    assert parse_goal_augment("noise+shift") == ("noise", "shift")
    assert parse_goal_augment(None) == parse_goal_augment("none") == parse_goal_augment("") == ()
    with pytest.raises(ValueError, match=r"unknown kinds \['jitter'\]"):
        parse_goal_augment("shift+jitter")
    with pytest.raises(ValueError, match="p=1.5"):
        GoalAugmentation("blur", p=1.5)


def test_p_is_the_share_of_goals_changed_and_the_rest_are_untouched():
    goal = _frames(400)
    out = GoalAugmentation("noise", p=0.5, generator=torch.Generator().manual_seed(1))(goal)
    changed = (out != goal).flatten(1).any(1)
    assert 0.4 < changed.float().mean() < 0.6
    assert out.dtype == torch.uint8 and goal.dtype == torch.uint8
    assert GoalAugmentation("noise", p=0.0)(goal) is goal


def test_shift_translates_each_goal_by_whole_pixels():
    goal = torch.zeros(64, 1, 16, 16, dtype=torch.uint8).expand(64, 3, 16, 16).clone()
    goal[:, :, 8, 8] = 255  # one bright pixel in the middle
    out = GoalAugmentation("shift", p=1.0, shift=3, generator=torch.Generator().manual_seed(0))(goal)
    rows, cols = [], []
    for img in out[:, 0]:
        (r, c), = img.nonzero().tolist()  # still exactly one bright pixel: moved, not blurred
        rows.append(r - 8)
        cols.append(c - 8)
    assert max(map(abs, rows + cols)) <= 3 and len(set(zip(rows, cols))) > 10  # each goal its own shift


def test_blur_smooths_and_noise_adds_grain_at_the_set_strength():
    goal = _frames(64)
    blurred = GoalAugmentation("blur", p=1.0, blur_sigma=1.5, generator=torch.Generator().manual_seed(0))(goal).float()
    # neighbouring pixels of random noise are uncorrelated; after a blur they are close
    assert (blurred[..., 1:] - blurred[..., :-1]).abs().mean() < 0.6 * (goal.float()[..., 1:] - goal.float()[..., :-1]).abs().mean()
    flat = torch.full((256, 3, 16, 16), 128, dtype=torch.uint8)
    noisy = GoalAugmentation("noise", p=1.0, noise_std=0.06, generator=torch.Generator().manual_seed(0))(flat).float()
    std = (noisy - 128).flatten(1).std(1)  # each goal's own strength, uniform in [0, 0.06 x 255]
    assert std.max() < 0.065 * 255 and 0.02 * 255 < std.mean() < 0.04 * 255


def test_same_generator_seed_same_corruption():
    goal = _frames()
    a = GoalAugmentation("shift+blur+noise", p=0.7, generator=torch.Generator().manual_seed(3))(goal)
    b = GoalAugmentation("shift+blur+noise", p=0.7, generator=torch.Generator().manual_seed(3))(goal)
    assert torch.equal(a, b)


def test_the_loss_corrupts_goals_only_in_training_batches():
    spec = Bounded(-1.0, 1.0, shape=(4,))
    actor = ChunkedDiffusionActor(spec, image_size=32, preset="small")
    seen = []
    actor.goal_encoder.register_forward_pre_hook(lambda module, args: seen.append(args[0].clone()))
    batch = TensorDict({"pixels": _frames(8), "goal_pixels": _frames(8, seed=1), "action_chunk": torch.rand(8, 16, 4) * 2 - 1}, [8])
    ChunkedDiffusionLoss(actor, goal_augment=GoalAugmentation("noise", p=1.0))(batch)["loss_diffusion"].backward()
    assert not torch.equal(seen[-1], batch["goal_pixels"])
    actor.sample_chunk(batch["pixels"][:1], batch["goal_pixels"][:1])  # acting: the goal as it is
    assert torch.equal(seen[-1], batch["goal_pixels"][:1])


def test_goal_size_averages_the_goal_down_before_its_encoder():
    spec = Bounded(-1.0, 1.0, shape=(4,))
    actor = ChunkedDiffusionActor(spec, image_size=32, preset="small", goal_size=16)
    seen = []
    actor.goal_encoder.register_forward_pre_hook(lambda module, args: seen.append(args[0]))
    obs, goal = _frames(2), _frames(2, seed=1)
    assert actor.sample_chunk(obs, goal).shape == (2, 16, 4)
    assert seen[-1].shape == (2, 3, 16, 16)
    assert torch.allclose(seen[-1], goal.float().view(2, 3, 16, 2, 16, 2).mean((3, 5)))  # 2x2 means
    # a grain of single pixels (+-20 in a checkerboard) cancels in the 2x2 means: the goal's features do not move,
    # while a full-size goal pathway sees it
    torch.manual_seed(0)
    mid = torch.randint(40, 216, (2, 3, 32, 32), dtype=torch.uint8)  # no pixel clipped by the grain
    grain = (mid.int() + 20 * torch.tensor([[1, -1], [-1, 1]]).repeat(16, 16)).to(torch.uint8)
    full = ChunkedDiffusionActor(spec, image_size=32, preset="small")
    features = lambda a, x: a.condition(obs, x)[:, a.preset.feature_dim:]  # noqa: E731
    assert torch.allclose(features(actor, mid), features(actor, grain), atol=1e-5)
    assert (features(full, mid) - features(full, grain)).abs().max() > 1e-3
    with pytest.raises(ValueError, match="goal_size=64 must be null or an int in"):
        ChunkedDiffusionActor(spec, image_size=32, preset="small", goal_size=64)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_augmentation_runs_on_the_goals_device():
    goal = _frames().cuda()
    out = GoalAugmentation("shift+blur+noise", p=1.0)(goal)
    assert out.device == goal.device and out.dtype == torch.uint8
