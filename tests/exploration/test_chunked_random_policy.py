import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Unbounded

from torchrl_vg.exploration import ChunkedRandomPolicy


def run(policy, n_envs, steps, reset_at=()):
    td = TensorDict({"is_init": torch.ones(n_envs, 1, dtype=torch.bool)}, [n_envs])
    actions, means = [], []
    for t in range(steps):
        if t:
            td["is_init"] = torch.zeros(n_envs, 1, dtype=torch.bool)
            for step, env in reset_at:
                if step == t:
                    td["is_init"][env] = True
        td = policy(td)
        actions.append(td["action"].clone())
        means.append(td["random_chunk_mean"].clone())
    return torch.stack(actions, 1), torch.stack(means, 1)


def test_chunk_means_are_uniform_and_steps_spread_by_sigma():
    spec = Bounded(-1.0, 1.0, shape=(4000, 3))
    policy = ChunkedRandomPolicy(spec, chunk_len=5, sigma=0.02, low=-0.5, high=0.5, seed=0)
    actions, means = run(policy, 4000, 10)
    # one mean per chunk: constant inside chunks of 5, new at step 5
    assert torch.equal(means[:, 0], means[:, 4]) and not torch.equal(means[:, 4], means[:, 5])
    m = means[:, 0].flatten()
    assert m.min() >= -0.5 and m.max() <= 0.5
    hist = torch.histc(m, bins=10, min=-0.5, max=0.5) / m.numel()
    assert (hist - 0.1).abs().max() < 0.015  # uniform: 12000 draws, sd of a bin ~0.0027
    assert abs(m.var().item() - 1 / 12) < 0.005
    spread = (actions - means).std().item()
    assert abs(spread - 0.02) < 0.002


def test_gripper_is_plus_minus_one_constant_per_chunk():
    spec = Bounded(-1.0, 1.0, shape=(500, 4))
    policy = ChunkedRandomPolicy(spec, chunk_len=4, gripper_dims=(3,), seed=1)
    actions, _ = run(policy, 500, 8)
    grip = actions[..., 3]
    assert set(grip.unique().tolist()) == {-1.0, 1.0}
    assert torch.equal(grip[:, 0:4], grip[:, :1].expand(-1, 4))
    assert abs(grip.mean().item()) < 0.1
    assert (actions.abs() <= 1).all()  # clipped to the spec


def test_reset_restarts_the_chunk_of_that_env_only():
    spec = Bounded(-1.0, 1.0, shape=(2, 2))
    policy = ChunkedRandomPolicy(spec, chunk_len=10, seed=0)
    _, means = run(policy, 2, 6, reset_at=[(3, 0)])
    assert not torch.equal(means[0, 2], means[0, 3])  # env 0 reset at step 3: new chunk
    assert torch.equal(means[1, 0], means[1, 5])  # env 1 keeps its chunk


def test_seeded_runs_repeat_exactly():
    spec = Bounded(-1.0, 1.0, shape=(3, 4))
    a, _ = run(ChunkedRandomPolicy(spec, chunk_len=3, gripper_dims=(3,), seed=7), 3, 9, reset_at=[(4, 1)])
    b, _ = run(ChunkedRandomPolicy(spec, chunk_len=3, gripper_dims=(3,), seed=7), 3, 9, reset_at=[(4, 1)])
    c, _ = run(ChunkedRandomPolicy(spec, chunk_len=3, gripper_dims=(3,), seed=8), 3, 9, reset_at=[(4, 1)])
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_bad_arguments():
    spec = Bounded(-1.0, 1.0, shape=(4,))
    with pytest.raises(TypeError, match="bounded action spec"):
        ChunkedRandomPolicy(Unbounded(shape=(4,)))
    with pytest.raises(ValueError, match="chunk_len=0"):
        ChunkedRandomPolicy(spec, chunk_len=0)
    with pytest.raises(ValueError, match=r"gripper_dims=\(4,\)"):
        ChunkedRandomPolicy(spec, gripper_dims=(4,))
    with pytest.raises(ValueError, match="must not exceed"):
        ChunkedRandomPolicy(spec, low=0.5, high=0.1)
    with pytest.raises(KeyError, match="InitTracker"):
        ChunkedRandomPolicy(spec)(TensorDict({}, []))


@pytest.mark.metaworld
def test_real_metaworld_chunks_restart_at_episode_resets():
    from torchrl.envs import InitTracker, TransformedEnv

    from torchrl_vg.envs import make_metaworld_env

    env = TransformedEnv(make_metaworld_env("door-open", image_size=32, max_episode_steps=10, seed=0), InitTracker())
    policy = ChunkedRandomPolicy(env.action_spec, chunk_len=4, gripper_dims=(3,), seed=0)
    td = env.rollout(25, policy, break_when_any_done=False)
    steps = td["random_chunk_step"].flatten().tolist()
    assert steps == [1, 2, 3, 4, 1, 2, 3, 4, 1, 2] * 2 + [1, 2, 3, 4, 1]
    assert td["is_init"].flatten().nonzero().flatten().tolist() == [0, 10, 20]
    assert (td["action"].abs() <= 1).all() and set(td["action"][:, 3].unique().tolist()) <= {-1.0, 1.0}
    # the arm really moves within the first episode: coherent chunks change the image
    assert (td["next", "pixels"][9].float() - td["pixels"][0].float()).abs().mean() > 0.5
    env.close()


def test_means_outside_the_spec_or_of_the_wrong_length_are_named():
    spec = Bounded(-1.0, 1.0, shape=(3,))
    with pytest.raises(ValueError, match=r"low=\[-2.0, -2.0, -2.0\] / high=\[1.0, 1.0, 1.0\] leave the action spec's bounds"):
        ChunkedRandomPolicy(spec, low=-2.0)
    with pytest.raises(ValueError, match=r"high=\[0.5, 0.5\] must be a number or 3 numbers"):
        ChunkedRandomPolicy(spec, high=[0.5, 0.5])
