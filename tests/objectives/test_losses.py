import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_vg.modules import ChunkedDiffusionActor, GoalConditionedMLPActor
from torchrl_vg.objectives import ChunkedDiffusionLoss, GoalConditionedBCLoss

SPEC = Bounded(torch.tensor([-1.0, 0.0, -2.0]), torch.tensor([1.0, 4.0, 2.0]), shape=(3,))


def _images(n, seed):
    return torch.randint(0, 256, (n, 3, 16, 16), dtype=torch.uint8, generator=torch.Generator().manual_seed(seed))


def _batch(n=6, horizon=4):
    chunk = SPEC.space.low + (SPEC.space.high - SPEC.space.low) * torch.rand(n, horizon, 3, generator=torch.Generator().manual_seed(2))
    return TensorDict({"pixels": _images(n, 0), "goal_pixels": _images(n, 1), "action_chunk": chunk}, [n])


def _diffusion_actor(**kwargs):
    torch.manual_seed(0)
    return ChunkedDiffusionActor(SPEC, image_size=16, horizon=4, n_action_steps=2, preset="small", **kwargs)


def test_diffusion_loss_is_the_noise_prediction_mse_of_the_normalised_chunk():
    actor = _diffusion_actor()
    batch = _batch()
    torch.manual_seed(7)
    loss = ChunkedDiffusionLoss(actor)(batch)["loss_diffusion"]
    torch.manual_seed(7)  # the same noise and steps, drawn in the loss's order
    clean = actor.normalize(batch["action_chunk"])
    assert clean.min() >= -1.0 and clean.max() <= 1.0  # env units -> [-1, 1] per dimension
    noise = torch.randn_like(clean)
    steps = torch.randint(0, actor.num_train_timesteps, (6,))
    noisy = actor.noise_scheduler.add_noise(clean, noise, steps)
    expected = (actor.predict_noise(noisy, steps, actor.condition(batch["pixels"], batch["goal_pixels"])) - noise).pow(2).mean()
    torch.testing.assert_close(loss, expected)


def test_diffusion_loss_reads_renamed_keys_and_ignores_goals_without_goal_conditioning():
    actor = _diffusion_actor(goal_conditioned=False)
    loss_fn = ChunkedDiffusionLoss(actor)
    loss_fn.set_keys(pixels="obs", action_chunk="actions")
    assert loss_fn.in_keys == ["obs", "actions"]
    batch = _batch().rename_key_("pixels", "obs").rename_key_("action_chunk", "actions")
    torch.manual_seed(3)
    a = loss_fn(batch)["loss_diffusion"]
    torch.manual_seed(3)
    b = loss_fn(batch.set("goal_pixels", _images(6, 9)))["loss_diffusion"]
    assert a.item() == b.item() and a.item() > 0


def test_diffusion_loss_names_a_chunk_of_the_wrong_shape():
    with pytest.raises(ValueError, match=r"action_chunk of shape \(6, 5, 3\) does not match the actor's \[horizon=4, action_dim=3\]"):
        ChunkedDiffusionLoss(_diffusion_actor())(_batch(horizon=5))


def test_bc_loss_of_a_relabelled_batch_targets_the_first_action_of_the_chunk():
    torch.manual_seed(0)
    actor = GoalConditionedMLPActor(SPEC, image_size=16, encoder="small", hidden_dim=32)
    loss_fn = GoalConditionedBCLoss(actor)
    batch = _batch()
    relabelled = loss_fn(batch)["loss_bc"]
    explicit = loss_fn(batch.clone().set("action", batch["action_chunk"][:, 0]))["loss_bc"]
    other = loss_fn(batch.clone().set("action", batch["action_chunk"][:, 1]))["loss_bc"]
    assert relabelled.item() == explicit.item() != other.item()
    # the MSE is taken in normalised action units
    head = actor.head(batch["pixels"], batch["goal_pixels"])
    torch.testing.assert_close(explicit, torch.nn.functional.mse_loss(head, actor.normalize(batch["action_chunk"][:, 0])))
    # the chunk's key is one of the loss's configurable keys
    loss_fn.set_keys(action_chunk="chunk")
    assert loss_fn(batch.clone().rename_key_("action_chunk", "chunk"))["loss_bc"].item() == relabelled.item()


def test_bc_loss_names_an_action_of_the_wrong_dimension():
    actor = GoalConditionedMLPActor(SPEC, image_size=16, encoder="small", hidden_dim=32)
    batch = _batch()
    with pytest.raises(ValueError, match=r"action of shape \(6, 1\) does not match the actor's \[batch, action_dim=3\]"):
        GoalConditionedBCLoss(actor)(batch.set("action", batch["action_chunk"][:, 0, :1]))  # would broadcast to [6, 3]
