"""Evaluation episodes on worker processes kept across evaluations: the same seeds give the same episodes, frame for
frame, in this process and on any number of workers, with the weights of the last sync."""

import functools

import pytest
import torch

from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.evaluation import EpisodeEvaluator, EvaluationWorkers, evaluate
from torchrl_vg.modules import ChunkedDiffusionActor
from torchrl_vg.video import OracleVideoModel

MAKE = functools.partial(make_metaworld_env, "door-open-v3", image_size=16, state="full", sim_state=True, max_episode_steps=12)
TASK = "open the door"


def stochastic_policy(seed: int = 0):
    """An untrained chunked diffusion policy: its actions are its sampling noise, so equal episodes need equal noise."""
    torch.manual_seed(seed)
    return ChunkedDiffusionActor(MAKE().action_spec, image_size=16, horizon=4, n_action_steps=2, preset="small", num_inference_steps=2).as_multistep()


def frames_of(episodes):
    return [torch.stack(frames) for _, _, _, frames in episodes]


@pytest.mark.metaworld
def test_workers_play_the_episodes_of_this_process_frame_for_frame_and_follow_each_sync():
    policy, oracle = stochastic_policy(), OracleVideoModel(image_size=16, num_frames=3)
    requests = [(TASK, s, 10, (2, 4), True) for s in (11, 12, 13)]
    here = EpisodeEvaluator({TASK: MAKE}, oracle, policy)
    before = [here.play(*r) for r in requests]
    assert [here.play(*r)[1] for r in requests] == [steps for _, steps, *_ in before]  # played again: the same
    workers = EvaluationWorkers({TASK: MAKE}, oracle, policy, 2)
    try:
        with pytest.raises(RuntimeError, match="before sync"):
            workers.play(requests)
        workers.sync(policy, oracle)
        pids = workers.pids()
        answered = []
        on_workers = workers.play(requests, on_episode=lambda i, episode: answered.append(i))
        assert answered == [0, 1, 2]
        for a, b in zip(frames_of(before), frames_of(on_workers)):
            assert torch.equal(a, b)  # layout, plans and the policy's noise: the episode's seed alone
        with torch.no_grad():  # new weights: the workers play them after the next sync, and only then
            for parameter in policy.parameters():
                parameter.add_(0.5 * torch.randn_like(parameter))
        after = [here.play(*r) for r in requests]
        assert any(not torch.equal(a, b) for a, b in zip(frames_of(before), frames_of(after)))
        stale = workers.play(requests)
        assert all(torch.equal(a, b) for a, b in zip(frames_of(before), frames_of(stale)))
        workers.sync(policy, oracle)
        fresh = workers.play(requests)
        assert all(torch.equal(a, b) for a, b in zip(frames_of(after), frames_of(fresh)))
        assert workers.pids() == pids and workers.version == 2  # the same processes across evaluations
        with pytest.raises(ValueError, match=r"^task_text='press the handle down' is not one of the workers' tasks \['open the door'\]"):
            evaluate(policy, MAKE, oracle, workers=workers, task_text="press the handle down", n_episodes=1, progress=False)
        path = workers.path
    finally:
        workers.shutdown()
        here.close()
    assert not path.exists()


@pytest.mark.metaworld
def test_evaluate_gives_the_same_successes_in_process_and_on_workers_of_its_own(tmp_path):
    """(Kept workers: the other tests of this file.)"""
    policy, oracle = stochastic_policy(1), OracleVideoModel(image_size=16, num_frames=3)
    kwargs = dict(task_text=TASK, n_episodes=3, max_steps=10, steps_per_subgoal=(2, 4), seed=5, n_videos=1, progress=False)
    rng = torch.get_rng_state()
    one = evaluate(policy, MAKE, oracle, out_dir=tmp_path / "one", **kwargs)
    assert torch.equal(torch.get_rng_state(), rng)  # the caller's random stream is left as it was
    two = evaluate(policy, MAKE, oracle, out_dir=tmp_path / "two", num_workers=2, **kwargs)
    assert two["successes"] == one["successes"] and two["episode_steps"] == one["episode_steps"]
    names = [p.name for p in (tmp_path / "one").glob("episode_*.mp4")]
    assert len(names) == 1 and names == [p.name for p in (tmp_path / "two").glob("episode_*.mp4")]


@pytest.mark.metaworld
def test_a_run_keeps_its_evaluation_workers_across_evaluations_and_matches_an_in_process_run(tmp_path):
    """A smoke run with eval.num_workers=2: one pool for both evaluations, and the same losses and successes as with 1."""
    from pathlib import Path

    import torchrl_vg
    from torchrl_vg.experiment import load_run_config, make_experiment

    config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"
    words = ["preset=smoke", "explore.n_random_init=1", "train.warm_start_steps=1", "train.iterations=2", "train.eval_every=2",
             "eval.n_episodes=2", "eval.n_videos=0"]
    histories, pools = {}, []
    for workers in (1, 2):
        x = make_experiment(load_run_config(config, [*words, f"eval.num_workers={workers}", f"out_dir={tmp_path / str(workers)}"]))
        evaluate_into = x.evaluate_into

        def spy(policy, folder, x=x, evaluate_into=evaluate_into):
            result = evaluate_into(policy, folder)
            pools.append(None if x.eval_workers is None else tuple(x.eval_workers.pids()))
            return result

        x.evaluate_into = spy
        try:
            history = x.trainer.train()
            weights = torch.cat([q.detach().flatten() for q in x.trainer.actor.parameters()])
            histories[workers] = ([{k: v for k, v in h.items() if k != "wall_time"} for h in history], weights)
        finally:
            x.shutdown()
        assert x.eval_workers is None
    assert pools[:2] == [None, None] and len(pools) == 4 and pools[2] == pools[3] and len(pools[2]) == 2
    assert histories[1][0] == histories[2][0] and len(histories[1][0]) == 2
    # evaluating left the training's random streams alone, either way (a shifted stream moves weights by ~1e-2; what is
    # left, ~1e-6, is float summation order: the same run twice in one pytest process shows it too)
    assert torch.allclose(histories[1][1], histories[2][1], atol=1e-4)


def test_a_wrapped_video_models_weights_reach_a_workers_copy():
    """A resize wrapper's diffusion model is what is copied to the CPU and what a sync hands over (a refined model)."""
    from torchrl_vg.collectors.episode_workers import WeightsFile, read_weights
    from torchrl_vg.evaluation.evaluation_workers import _cpu_copy
    from torchrl_vg.video import AVDCVideoModel, ResizedVideoModel
    from torchrl_vg.video_model import video_module

    wrapped = ResizedVideoModel(AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=lambda texts: torch.ones(len(texts), 1, 384)), 16)
    copy = _cpu_copy(wrapped)
    assert video_module(copy) is not video_module(wrapped) and video_module(OracleVideoModel(image_size=16)) is None
    with torch.no_grad():
        for parameter in video_module(wrapped).parameters():
            parameter.add_(1.0)
    weights = WeightsFile()
    version = weights.write(policy=torch.nn.Linear(1, 1), video_model=video_module(wrapped))
    assert read_weights(weights.path, version, 0, video_model=video_module(copy)) == version
    assert all(torch.equal(a, b) for a, b in zip(video_module(copy).state_dict().values(), video_module(wrapped).state_dict().values()))
    assert read_weights(weights.path, version, version, video_model=None) == version  # already held: not read again
    weights.close()
    assert not weights.path.parent.exists()
