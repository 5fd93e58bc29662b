"""Evaluation on lockstep env workers (``lockstep=True``: TorchRL ``ParallelEnv``, the policy batched in this process): the same seed
gives the same layouts whatever the worker count. Episode workers: tests/evaluation/test_evaluation_workers.py."""

import functools

import pytest
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Compose, InitTracker, SerialEnv, TransformedEnv

from torchrl_vg.collectors import resolve_num_workers
from torchrl_vg.data import ScriptedExpertPolicy
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.envs.transforms import VideoSubgoalTransform
from torchrl_vg.evaluation import evaluate
from torchrl_vg.modules import ChunkedDiffusionActor
from torchrl_vg.video import OracleVideoModel

MAKE = functools.partial(make_metaworld_env, "handle-press", image_size=16, state="full", sim_state=True, max_episode_steps=60)


class FirstFrames(TensorDictModuleBase):
    """The scripted expert, remembering the frame each env's episode starts from (``is_init`` rows)."""

    def __init__(self):
        super().__init__()
        self.expert = ScriptedExpertPolicy("handle-press")
        self.in_keys, self.out_keys = self.expert.in_keys + ["pixels", "is_init"], self.expert.out_keys
        self.first_frames = []

    def forward(self, td):
        init = td["is_init"].reshape(-1)
        self.first_frames += [bytes(f.numpy()) for f in td["pixels"].reshape(-1, *td["pixels"].shape[-3:])[init]]
        return self.expert(td)


class CountingOracle(OracleVideoModel):
    """The oracle, noting the batch size of every ``generate`` call."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.batches = []

    def generate(self, pixels, tasks, **kwargs):
        self.batches.append(len(tasks))
        return super().generate(pixels, tasks, **kwargs)


@pytest.mark.metaworld
def test_one_and_two_lockstep_workers_give_the_same_layouts_and_successes(tmp_path):
    """Same seed, 1 vs 2 lockstep workers: byte-identical first frames, the same successes and lengths per episode, videos of the first."""
    results, policies, oracles = {}, {}, {}
    for workers in (1, 2):
        policies[workers], oracles[workers] = FirstFrames(), CountingOracle(image_size=16, num_frames=3)
        results[workers] = evaluate(
            policies[workers], MAKE, oracles[workers], task_text="press the handle down", n_episodes=3,
            max_steps=40, steps_per_subgoal=(3, 6), seed=7, n_videos=2, out_dir=tmp_path / str(workers), progress=False, num_workers=workers,
            lockstep=True,
        )
    one, two = results[1], results[2]
    assert one["successes"] == two["successes"] and one["episode_steps"] == two["episode_steps"]
    assert sum(one["successes"]) >= 2 and len(one["episode_steps"]) == 3 and max(one["episode_steps"]) <= 40
    assert oracles[2].batches[0] == 2 and set(oracles[1].batches) == {1}  # the workers' first plans in one batched call
    frames_one, frames_two = policies[1].first_frames, policies[2].first_frames
    assert len(frames_one) == 3 and len(set(frames_one)) == 3  # three episodes, three layouts
    assert sorted(frames_one) == sorted(frames_two)  # the same layouts, whichever worker ran them
    for workers in (1, 2):
        assert sorted(p.name for p in (tmp_path / str(workers)).glob("episode_*.mp4")) == [
            f"episode_{i:02d}_{'success' if s else 'failure'}.mp4" for i, s in enumerate(one["successes"][:2])
        ]


@pytest.mark.metaworld
def test_a_left_still_env_keeps_its_subgoal_counters_and_seeded_rows_their_budgets():
    """TorchRL's partial step (``"_step"``) leaves an env's counters alone; rows seeded alike draw alike budgets."""
    transform = VideoSubgoalTransform(OracleVideoModel(image_size=16, num_frames=3), steps_per_subgoal=(2, 9), tasks=["press the handle down"])
    env = TransformedEnv(SerialEnv(2, MAKE), Compose(InitTracker(), transform))
    transform.seed_envs({0: 5, 1: 5})
    td = env.reset(list_of_kwargs=[{"seed": 1}, {"seed": 2}])
    assert td["subgoal_budget"][0] == td["subgoal_budget"][1]
    before = td["subgoal_steps"].clone()
    td = ScriptedExpertPolicy("handle-press")(td)
    td.set("_step", torch.tensor([[True], [False]]))
    out = env.step(td)["next"]
    assert out["subgoal_steps"][0] == before[0] + 1 and out["subgoal_steps"][1] == before[1]
    env.close()


@pytest.mark.metaworld
def test_a_chunked_diffusion_policy_runs_across_partial_resets_of_a_batch():
    """The real policy (chunk caches in the tensordict, per-env is_init) on a batch of 2 envs that restart one at a time
    (evaluate's episode loop on an in-process batch: worker processes would add their start-up to the test)."""
    from tqdm import tqdm

    from torchrl_vg.evaluation.evaluate import _run_episodes

    actor = ChunkedDiffusionActor(MAKE().action_spec, image_size=16, horizon=4, n_action_steps=2, preset="small", num_inference_steps=2)
    transform = VideoSubgoalTransform(OracleVideoModel(image_size=16, num_frames=2), steps_per_subgoal=2, tasks=["press the handle down"])
    env = TransformedEnv(SerialEnv(2, MAKE), Compose(InitTracker(), transform))
    with tqdm(disable=True) as bar:
        episodes = _run_episodes(env, transform, actor.as_multistep(), [11, 12, 13], max_steps=5, n_record=3, bar=bar)
    env.close()
    assert [steps for _, steps, _, _ in episodes] == [5, 5, 5]
    assert all(len(goals) == len(frames) == 6 for _, _, goals, frames in episodes)  # the first frame and 5 steps each
    assert len({bytes(frames[0].numpy()) for _, _, _, frames in episodes}) == 3  # the restarted env got its own layout


@pytest.mark.parametrize("bad", [0, -1, 1.5, "two", True, None])
def test_bad_worker_counts_are_named_in_one_line(bad):
    with pytest.raises(ValueError, match=r"num_workers=.* must be an int >= 1 or 'auto'") as err:
        evaluate(None, MAKE, None, task_text="x", n_episodes=2, num_workers=bad)
    assert "\n" not in str(err.value)
    assert resolve_num_workers("auto", 3) in (1, 2, 3) and resolve_num_workers(8, 3) == 3


def test_the_config_key_is_auto_in_the_paper_preset_and_a_bad_one_is_named_before_anything_is_built(tmp_path):
    from pathlib import Path

    import torchrl_vg
    from torchrl_vg.experiment import load_run_config, make_experiment

    config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"
    assert load_run_config(config, ["preset=paper", f"out_dir={tmp_path}"])["eval"]["num_workers"] == "auto"
    for preset in ("small", "smoke"):  # their figures were measured in-process
        assert load_run_config(config, [f"preset={preset}", f"out_dir={tmp_path}"])["eval"]["num_workers"] == 1
    with pytest.raises(ValueError, match=r"^eval.num_workers='two' must be an int >= 1 or 'auto'"):
        make_experiment(load_run_config(config, ["preset=smoke", "eval.num_workers=two", f"out_dir={tmp_path}"]))
