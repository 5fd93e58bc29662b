import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, OneHot

from torchrl_vg.modules import GoalConditionedMLPActor
from torchrl_vg.objectives import GoalConditionedBCLoss


def square_at(i, n, size=16):
    """Goals that differ by where a white square is (spatial-softmax features see positions)."""
    img = torch.full((n, 3, size, size), 60, dtype=torch.uint8)
    r, c = [(2, 2), (2, 10), (10, 2), (10, 10)][i]
    img[:, :, r : r + 4, c : c + 4] = 255
    return img


def images(n, value=None, size=16):
    if value is None:
        return torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8)
    return torch.full((n, 3, size, size), value, dtype=torch.uint8)


def test_continuous_shapes_and_bounds():
    spec = Bounded(torch.tensor([-1.0, 0.0]), torch.tensor([1.0, 2.0]), shape=(2,))
    actor = GoalConditionedMLPActor(spec, image_size=16, encoder="small")
    out = actor(TensorDict({"pixels": images(5), "goal_pixels": images(5)}, [5]))
    assert out["action"].shape == (5, 2)
    assert (out["action"] >= spec.space.low).all() and (out["action"] <= spec.space.high).all()
    single = actor(TensorDict({"pixels": images(1)[0], "goal_pixels": images(1)[0]}, []))
    assert single["action"].shape == (2,)


@pytest.mark.parametrize("spec", [Categorical(4), OneHot(4)])
def test_discrete_learns_goal_to_action(spec):
    torch.manual_seed(0)
    actor = GoalConditionedMLPActor(spec, image_size=16, discrete=True, encoder="small", hidden_dim=64)
    loss_fn = GoalConditionedBCLoss(actor)
    goals = torch.cat([square_at(i, 4) for i in range(4)])
    index = torch.arange(4).repeat_interleave(4)
    target = torch.nn.functional.one_hot(index, 4) if isinstance(spec, OneHot) else index
    batch = TensorDict({"pixels": images(16, 128), "goal_pixels": goals, "action": target}, [16])
    opt = torch.optim.Adam(actor.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        loss = loss_fn(batch)["loss_bc"]
        first = loss.item() if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.1 * first
    out = actor(batch.exclude("action"))
    assert torch.equal(out["action"], target)
    assert out["action_logits"].shape == (16, 4)


def test_continuous_regression_learns():
    torch.manual_seed(0)
    spec = Bounded(-1.0, 1.0, shape=(3,))
    actor = GoalConditionedMLPActor(spec, image_size=16, encoder="small", hidden_dim=64)
    loss_fn = GoalConditionedBCLoss(actor)
    goals = torch.cat([square_at(0, 8), square_at(3, 8)])
    target = torch.cat([torch.tensor([[0.5, -0.5, 0.2]]).expand(8, 3), torch.tensor([[-0.5, 0.5, -0.2]]).expand(8, 3)])
    batch = TensorDict({"pixels": images(16, 128), "goal_pixels": goals, "action": target}, [16])
    opt = torch.optim.Adam(actor.parameters(), lr=3e-3)
    for _ in range(150):
        loss = loss_fn(batch)["loss_bc"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert (actor(batch.exclude("action"))["action"] - target).abs().max() < 0.1


def test_bad_arguments():
    with pytest.raises(ValueError, match="discrete=False does not match the action spec Categorical"):
        GoalConditionedMLPActor(Categorical(4), image_size=16)
    with pytest.raises(ValueError, match="encoder='vit'"):
        GoalConditionedMLPActor(Bounded(-1.0, 1.0, shape=(2,)), image_size=16, encoder="vit")
    actor = GoalConditionedMLPActor(Bounded(-1.0, 1.0, shape=(2,)), image_size=16, encoder="small")
    with pytest.raises(ValueError, match=r"pixels must be uint8 \[..., 3, 16, 16\]"):
        actor(TensorDict({"pixels": images(1, size=32), "goal_pixels": images(1, size=32)}, [1]))


def test_keys_are_the_actors_own():
    actor = GoalConditionedMLPActor(Categorical(4), image_size=16, discrete=True, encoder="small",
                                    in_keys=["rgb", ("plan", "goal")], out_keys=["act", "logits"])
    td = TensorDict({"rgb": images(2), "plan": TensorDict({"goal": images(2)}, [2])}, [2])
    out = actor(td)
    assert actor.in_keys == ["rgb", ("plan", "goal")] and out["act"].shape == (2,) and out["logits"].shape == (2, 4)
    assert "action" not in out.keys()
    with pytest.raises(ValueError, match=r"out_keys=\['act'\] must name 2 keys"):
        GoalConditionedMLPActor(Categorical(4), image_size=16, discrete=True, encoder="small", out_keys=["act"])
