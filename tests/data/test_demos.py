import numpy as np
import pytest
import torch

from torchrl_vg.data import load_expert_episodes, record_expert_episodes
from torchrl_vg.envs import PAPER_TASKS

pytestmark = pytest.mark.metaworld


def test_episodes_end_at_success_and_round_trip(tmp_path):
    demos = record_expert_episodes(
        "handle-press", 2, image_size=32, seed=0, keep_actions=True, out_dir=tmp_path, progress=False
    )
    assert len(demos) == 2 and demos.n_failed == 0
    for ep in demos:
        assert ep.frames.dtype == torch.uint8 and ep.frames.shape[1:] == (3, 32, 32)
        assert ep.actions.shape == (ep.frames.shape[0] - 1, 4)
        assert 10 < ep.frames.shape[0] < 200
        assert ep.task == "handle-press-v3" and ep.task_text == "press the handle down"
    # fresh layouts: the two episodes start from different scenes
    assert not torch.equal(demos[0].frames[0], demos[1].frames[0])
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["handle-press-v3_0000.npz", "handle-press-v3_0001.npz"]
    loaded = load_expert_episodes(tmp_path)
    for a, b in zip(demos, loaded):
        assert torch.equal(a.frames, b.frames) and torch.equal(a.actions, b.actions)
        assert a.task_text == b.task_text
    with pytest.raises(ValueError, match=r"no episodes of task='door-open' in .* \(it has \['handle-press-v3'\]\)"):
        load_expert_episodes(tmp_path, task="door-open")  # a filter that matches nothing is an error, not an empty set
    # reproducible from the seed, and actions are only kept when asked
    again = record_expert_episodes("handle-press", 1, image_size=32, seed=0, progress=False)
    assert torch.equal(again[0].frames, demos[0].frames) and again[0].actions is None


def test_failures_are_dropped_and_counted():
    demos = record_expert_episodes(
        "door-open", 2, image_size=32, max_episode_steps=5, max_attempts=3, progress=False
    )
    assert len(demos) == 0 and demos.n_failed == 3


def test_corrupt_or_missing_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="no expert episodes"):
        load_expert_episodes(tmp_path)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz is not a valid expert episode"):
        load_expert_episodes(tmp_path)
    np.savez(tmp_path / "bad.npz", frames=np.zeros((2, 8, 8), np.float32), task="x", task_text="x")
    with pytest.raises(ValueError, match="frames must be uint8"):
        load_expert_episodes(tmp_path)


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_expert_solves_each_paper_task(task):
    """The success flag fires for all six tasks of the paper when the scripted expert acts."""
    demos = record_expert_episodes(task, 1, image_size=32, seed=1, max_attempts=2, progress=False)
    assert len(demos) == 1
    assert demos[0].frames[-1].float().std() > 10
