import pytest
import torch

from torchrl_vg.video import AVDCVideoModel, ConsensusVideoModel, OracleVideoModel, ResizedVideoModel, VideoModel
from torchrl_vg.video.consensus import medoid


class Draws(VideoModel):
    """Hands out fixed plans in turn (one per start frame and draw), and records what it was asked."""

    num_frames = 1

    def __init__(self, values):
        self.values, self.calls = list(values), []

    def generate(self, pixels, tasks, *, num_frames=None, generator=None, **conditions):
        self.calls.append((pixels.shape[0], list(tasks), conditions))
        plans = [torch.full((1, 3, 2, 2), self.values.pop(0), dtype=torch.uint8) for _ in range(pixels.shape[0])]
        return torch.stack(plans)


def test_the_medoid_of_each_start_frames_draws_is_returned_and_inputs_are_repeated_per_draw():
    # start frame 0 draws 10, 12, 200 (an outlier): 12 or 10 are central, 10 wins only if it is closer; start frame 1: 90, 50, 60
    inner = Draws([10, 12, 200, 90, 50, 60])
    model = ConsensusVideoModel(inner, samples=3)
    start = torch.zeros(2, 3, 2, 2, dtype=torch.uint8)
    state = torch.tensor([[1.0], [2.0]])
    plans = model.generate(start, ["a", "b"], sim_state=state)
    assert plans[:, 0, 0, 0, 0].tolist() == [12, 60]
    (n, tasks, conditions), = inner.calls  # one batched call for all the draws
    assert n == 6 and tasks == ["a", "a", "a", "b", "b", "b"] and conditions["sim_state"].flatten().tolist() == [1, 1, 1, 2, 2, 2]
    assert medoid(torch.tensor([[[3.0], [3.0], [0.0]]])).tolist() == [0]  # a tie goes to the first
    lists = Draws([1, 2, 3])
    ConsensusVideoModel(lists, samples=3).generate(start[:1], ["a"], layout=["kitchen"])
    assert lists.calls[0][2]["layout"] == ["kitchen"] * 3  # a list of one entry per start frame is repeated too
    with pytest.raises(TypeError, match=r"repeats each start frame's 'layout' per draw: give a tensor \(or a list\) of 1 rows, not str"):
        ConsensusVideoModel(Draws([1, 2, 3]), samples=3).generate(start[:1], ["a"], layout="kitchen")


def test_a_diffusion_models_consensus_is_one_of_its_draws_and_seeded():
    text = lambda texts: torch.ones(len(texts), 1, 384)  # noqa: E731
    torch.manual_seed(0)
    inner = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text, num_inference_steps=2)
    model = ConsensusVideoModel(inner, samples=4)
    start = torch.randint(0, 256, (2, 3, 8, 8), dtype=torch.uint8)
    a = model.generate(start, ["open the door"] * 2, generator=torch.Generator().manual_seed(3))
    b = model.generate(start, ["open the door"] * 2, generator=torch.Generator().manual_seed(3))
    assert a.shape == (2, 2, 3, 8, 8) and torch.equal(a, b)
    draws = inner.generate(start.repeat_interleave(4, 0), ["open the door"] * 8, generator=torch.Generator().manual_seed(3))
    assert any(torch.equal(a[0], d) for d in draws[:4]) and any(torch.equal(a[1], d) for d in draws[4:])
    assert not all(torch.equal(draws[0], d) for d in draws[1:4])  # the draws differ: there was a choice
    resized = ResizedVideoModel(model, 16)  # composes with the other wrappers
    assert resized.generate(torch.zeros(1, 3, 16, 16, dtype=torch.uint8), ["open the door"]).shape == (1, 2, 3, 16, 16)
    with pytest.raises(ValueError, match=r"samples=2 must be an int >= 3"):
        ConsensusVideoModel(inner, samples=2)


@pytest.mark.metaworld
def test_the_consensus_of_the_oracle_on_a_real_env_is_the_oracles_plan():
    """The oracle is deterministic: its consensus is its plan, with each start frame's sim state handed to every draw."""
    from torchrl_vg.envs import make_metaworld_env

    env = make_metaworld_env("door-open-v3", image_size=16, seed=1, state="full", sim_state=True, max_episode_steps=60)
    td = env.reset()
    oracle = OracleVideoModel(image_size=16, num_frames=3, max_steps=60)
    plan = oracle.generate(td["pixels"][None], [env.task_text], sim_state=td["sim_state"][None])
    consensus = ConsensusVideoModel(oracle, samples=3).generate(td["pixels"][None], [env.task_text], sim_state=td["sim_state"][None])
    assert torch.equal(plan, consensus) and consensus.float().std() > 5
    oracle.close()
    env.close()
