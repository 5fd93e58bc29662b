import functools

import pytest
import torch

from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.video import AVDCVideoModel, OracleVideoModel, ResizedVideoModel, VideoModelRefiner
from torchrl_vg.video.refine import trainable_video_model

_TEXT = lambda texts: torch.ones(len(texts), 1, 384)  # noqa: E731
TASK = "open the door"


def tiny_model(size=8, seed=0):
    torch.manual_seed(seed)
    return AVDCVideoModel("tiny", image_size=size, num_frames=2, text_encoder=_TEXT, num_inference_steps=2).eval()


def frames(value, n=6, size=8):
    return torch.full((n, 3, size, size), value, dtype=torch.uint8)


def weights(model):
    return {k: v.clone() for k, v in model.net.state_dict().items()}


def same(a, b):
    return all(torch.equal(a[k], b[k]) for k in a)


def test_only_successes_are_kept_and_no_round_before_the_schedule():
    model = tiny_model()
    before = weights(model)
    refiner = VideoModelRefiner(model, every=10, steps=2, batch_size=2)
    for value, success in ((10, True), (20, False), (30, True)):
        assert refiner.observe(frames(value), success, TASK) is None
    assert [int(ep.frames[0, 0, 0, 0]) for ep in refiner.episodes] == [10, 30]
    assert all(ep.frames.dtype == torch.uint8 and ep.task_text == TASK for ep in refiner.episodes)
    assert (refiner.seen, refiner.kept, refiner.rounds) == (3, 2, 0) and same(before, weights(model))


def test_rounds_run_every_k_episodes_and_change_the_planning_weights():
    model = tiny_model()
    before = weights(model)
    refiner = VideoModelRefiner(model, every=2, steps=3, batch_size=2, min_episodes=1)
    assert refiner.observe(frames(10), False, TASK) is None
    assert refiner.observe(frames(20), False, TASK) is None  # a round is due, but nothing is kept: none
    assert refiner.observe(frames(30), True, TASK) is None and same(before, weights(model))
    stats = refiner.observe(frames(40), False, TASK)
    assert stats["refine/steps"] == 3 and stats["refine/clips"] == 6 and stats["refine/episodes"] == 1 and stats["refine/loss"] > 0
    after = weights(model)
    assert not same(before, after) and not model.training
    # the model plans with the EMA, not the raw training weights
    assert not same(after, refiner._train_weights)
    assert model.generate(frames(0, 1)[:], [TASK]).shape == (1, 2, 3, 8, 8)


def test_demos_are_mixed_in_and_frames_resized_to_the_inner_model():
    model = tiny_model()
    demos = [ExpertEpisode(frames(200), "door-open-v3", TASK)]
    refiner = VideoModelRefiner(ResizedVideoModel(model, 16), every=1, steps=1, batch_size=4, demos=demos, kept_share=0.5, min_episodes=1)
    assert refiner.model is model
    refiner.observe(frames(10, size=16), True, TASK)
    assert refiner.episodes[0].frames.shape == (6, 3, 8, 8)
    start, clip, tasks = refiner._clips()
    assert start.shape == (4, 3, 8, 8) and len(tasks) == 4
    assert sorted(int(v) for v in start[:, 0, 4, 4]) == [10, 10, 200, 200]  # half kept, half demos


def test_count_cap_keeps_the_newest():
    refiner = VideoModelRefiner(tiny_model(), every=100, max_episodes=2, min_episodes=1)
    for value in (1, 2, 3, 4):
        refiner.observe(frames(value), True, TASK)
    assert [int(ep.frames[0, 0, 0, 0]) for ep in refiner.episodes] == [3, 4] and refiner.kept == 4


def test_state_dict_round_trip_resumes_the_same_run(tmp_path):
    def run(refiner, values):
        for v in values:
            refiner.observe(frames(v), True, TASK)

    a = VideoModelRefiner(tiny_model(), every=2, steps=2, batch_size=2, max_episodes=3, min_episodes=1, seed=1)
    torch.manual_seed(5)
    run(a, (10, 20))
    torch.save(a.state_dict(), tmp_path / "r.pt")
    b = VideoModelRefiner(tiny_model(), every=2, steps=2, batch_size=2, max_episodes=3, min_episodes=1, seed=1)
    b.load_state_dict(torch.load(tmp_path / "r.pt", weights_only=True))
    assert same(weights(a.model), weights(b.model)) and same(a._train_weights, b._train_weights)
    assert [ep.frames.tolist() for ep in a.episodes] == [ep.frames.tolist() for ep in b.episodes]
    assert (b.seen, b.kept, b.rounds, b.total_steps) == (2, 2, 1, 2)
    for r in (a, b):  # the next round of each is the same
        torch.manual_seed(7)
        run(r, (30, 40))
    assert same(weights(a.model), weights(b.model)) and len(b.episodes) == 3


def test_refuses_models_it_cannot_train():
    with pytest.raises(ValueError, match="not OracleVideoModel"):
        VideoModelRefiner(OracleVideoModel(image_size=16), every=1)
    with pytest.raises(ValueError, match="reference_plan"):
        trainable_video_model(AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=_TEXT, reference_plan=True))
    with pytest.raises(ValueError, match="every=0"):
        VideoModelRefiner(tiny_model(), every=0)
    with pytest.raises(ValueError, match="min_episodes=9 is above max_episodes=4"):
        VideoModelRefiner(tiny_model(), every=1, min_episodes=9, max_episodes=4)


def test_a_kept_episode_ends_at_its_first_success_as_a_demo_does():
    refiner = VideoModelRefiner(tiny_model(), every=100)
    episode = torch.arange(10, dtype=torch.uint8).view(10, 1, 1, 1).expand(10, 3, 8, 8).contiguous()
    refiner.observe(episode, True, TASK, success_step=3)  # the observation after step 3 (frame 4) succeeded
    refiner.observe(episode, True, TASK)  # not known: whole
    assert [ep.frames[:, 0, 0, 0].tolist() for ep in refiner.episodes] == [[0, 1, 2, 3, 4], list(range(10))]


def test_no_round_before_min_episodes_and_the_ema_starts_at_the_planning_weights():
    model = tiny_model()
    before = weights(model)
    refiner = VideoModelRefiner(model, every=1, steps=1, batch_size=2, min_episodes=2, lr=1e-2)
    assert refiner.observe(frames(10), True, TASK) is None and same(before, weights(model))  # one kept: no round
    assert refiner.observe(frames(20), True, TASK)["refine/steps"] == 1
    after, trained = weights(model), refiner._train_weights
    # constant decay 0.99 from the base weights: after one step the plans move 1 % of the way to the trained weights
    for k in before:
        if before[k].is_floating_point() and not torch.equal(before[k], trained[k]):
            torch.testing.assert_close(after[k], 0.99 * before[k] + 0.01 * trained[k], rtol=1e-4, atol=1e-6)


def test_config_switch_off_by_default_and_refused_for_the_oracle():
    from pathlib import Path

    import torchrl_vg
    from torchrl_vg.experiment import load_run_config
    from torchrl_vg.experiment.components import make_refiner

    config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"
    cfg = load_run_config(config, ["preset=smoke"])
    assert cfg["video"]["refine_every"] == 0 and make_refiner(cfg, OracleVideoModel(image_size=16)) is None
    on = load_run_config(config, ["preset=smoke", "video.refine_every=2", "video.refine_steps=3", "video.model=oracle"])
    with pytest.raises(ValueError, match="video.refine_every=0"):
        make_refiner(on, OracleVideoModel(image_size=16))
    on["video"]["model"] = "no/such/some.pt"  # a checkpoint with no demos beside it: none mixed in
    refiner = make_refiner(on, tiny_model())
    assert (refiner.every, refiner.steps, refiner.max_episodes, refiner.min_episodes, refiner.demos) == (2, 3, 50, 5, [])
    assert refiner.optimizer.param_groups[0]["lr"] == on["video"]["refine_lr"] == 3e-4
    on["explore"]["ray"] = True
    with pytest.raises(ValueError, match="Ray's actors plan with the video model they started with"):
        make_refiner(on, tiny_model())


@pytest.mark.metaworld
def test_trainer_feeds_the_collectors_video_episodes_and_checkpoints_the_refiner(tmp_path):
    from torchrl_vg.collectors import VideoGuidedCollector
    from torchrl_vg.data import HindsightReplayBuffer
    from torchrl_vg.envs import make_metaworld_env
    from torchrl_vg.modules import GoalConditionedMLPActor, PolicyEMA
    from torchrl_vg.objectives import GoalConditionedBCLoss
    from torchrl_vg.trainers import VideoGuidedTrainer

    class Recording(VideoModelRefiner):
        def observe(self, frames, success, task_text, success_step=None):
            self.calls.append((frames.clone(), success, task_text, success_step))
            return super().observe(frames, True, task_text)  # as if each had succeeded: the rounds run

    make = functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=8)
    model = tiny_model(size=16)
    actor = GoalConditionedMLPActor(make().action_spec, image_size=16, encoder="small")
    ema = PolicyEMA(actor)
    buffer = HindsightReplayBuffer({"random": 10, "video": 10}, horizon=1, batch_size=4, random_fraction=0.3, max_episode_steps=8, seed=0)
    collector = VideoGuidedCollector({TASK: make}, model, ema.module, buffer, episode_steps=8, n_random_init=1, n_random_extra=0,
                                     video_every=1, steps_per_subgoal=4)
    refiner = Recording(model, every=2, steps=1, batch_size=2, min_episodes=1)
    refiner.calls = []
    trainer = VideoGuidedTrainer(GoalConditionedBCLoss(actor), collector, buffer, ema, warm_start_steps=1, iterations=2, out_dir=tmp_path,
                                 progress=False, refiner=refiner)
    trainer.train()
    collector.shutdown()
    stats = collector.stats[TASK]["video"]
    writer = buffer.pools["video"]
    assert len(refiner.calls) == stats.episodes == 2 and refiner.rounds == 1
    assert [s for _, s, _, _ in refiner.calls] == [s for _, s in stats.history]
    assert [k for *_, k in refiner.calls] == list(collector.success_steps[TASK]) and all(k == -1 or 0 <= k < 8 for *_, k in refiner.calls)
    for (f, _, task, _), (_, start, length, _) in zip(refiner.calls, writer.episodes):
        assert task == TASK and f.dtype == torch.uint8 and torch.equal(f, writer.frames[torch.arange(start, start + length)].get("pixels"))
    state = trainer.state_dict()
    assert state["refiner"]["counts"] == [2, 2, 1, 1]
    again = VideoModelRefiner(tiny_model(size=16, seed=3), every=2, steps=1, batch_size=2)
    off = VideoGuidedTrainer(GoalConditionedBCLoss(actor), None, buffer, ema, out_dir=tmp_path, progress=False)
    assert "refiner" not in off.state_dict()  # the default: no refiner, the checkpoint as before
    off.refiner = again
    off.load_state_dict(state)
    assert same(weights(again.model), weights(model)) and again.rounds == 1
