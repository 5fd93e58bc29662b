import functools

import pytest
import torch

from torchrl_vg.collectors import VideoGuidedCollector
from torchrl_vg.data import HindsightReplayBuffer
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.modules import ChunkedDiffusionActor, PolicyEMA, PolicyPreset
from torchrl_vg.objectives import ChunkedDiffusionLoss
from torchrl_vg.trainers import VideoGuidedTrainer
from torchrl_vg.video import VideoModel

pytestmark = pytest.mark.metaworld

TINY = PolicyPreset("small", 16, 4, (32, 64), 3, 16, 8, (8, 8, 8, 8))
STEPS = 12  # episode length


class StillModel(VideoModel):
    """Plans that repeat the start frame (cheap and deterministic)."""

    num_frames = 2

    def generate(self, pixels, tasks, *, num_frames=None, generator=None):
        self.check_inputs(pixels, tasks)
        return pixels.unsqueeze(1).expand(-1, num_frames or self.num_frames, -1, -1, -1).clone()


def build(out_dir, evaluate_fn=None, **trainer_kwargs):
    torch.manual_seed(0)
    make = {"open the door": functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=STEPS)}
    spec = make_metaworld_env("door-open-v3", image_size=16).action_spec
    actor = ChunkedDiffusionActor(spec, image_size=16, horizon=4, n_action_steps=2, preset=TINY, num_inference_steps=2)
    ema = PolicyEMA(actor)
    policy = ema.module.as_multistep()
    buffer = HindsightReplayBuffer({"random": 6, "video": 6}, horizon=4, batch_size=8, random_fraction=0.3, max_episode_steps=STEPS, seed=0)
    collector = VideoGuidedCollector(
        make, StillModel(), policy, buffer, episode_steps=STEPS, n_random_init=2, n_random_extra=1, random_every=3, video_every=2,
        steps_per_subgoal=(3, 5), random_policy_kwargs={"chunk_len": 4}, seed=0,
    )
    kwargs = dict(warm_start_steps=3, iterations=6, out_dir=out_dir, progress=False, log_every=1)
    kwargs.update(trainer_kwargs)
    trainer = VideoGuidedTrainer(ChunkedDiffusionLoss(actor), collector, buffer, ema, env_policy=policy, evaluate_fn=evaluate_fn, **kwargs)
    return trainer


def test_schedule_losses_and_evaluations(tmp_path):
    calls = []

    def evaluate_fn(policy, iteration):
        calls.append(iteration)
        return {"success_rate": 0.5}

    trainer = build(tmp_path, evaluate_fn, eval_every=3)
    before = {k: v.clone() for k, v in trainer.actor.state_dict().items()}
    history = trainer.train()
    assert trainer.step == 9 and trainer.iteration == 6
    assert calls == [0, 3, 6] and [h["iteration"] for h in history] == [0, 3, 6]
    assert history[-1]["frames"] == trainer.frames() > 0
    summary = trainer.collector.summary()["open the door"]
    # 2 initial random + 1 at iterations 3 and 6; video at 2, 4, 6
    assert summary["random_episodes"] == 4 and summary["video_episodes"] == 3
    assert any(not torch.equal(before[k], v) for k, v in trainer.actor.state_dict().items())
    assert (tmp_path / "history.json").exists() and (tmp_path / "success_curve.png").stat().st_size > 1000
    trainer.collector.shutdown()


def test_the_evaluation_after_the_warm_start_can_be_skipped(tmp_path):
    calls = []
    trainer = build(tmp_path, lambda policy, it: calls.append(it) or {"success_rate": 0.0}, eval_every=3, eval_after_warm_start=False)
    trainer.train()
    assert calls == [3, 6]  # not iteration 0; the end's still runs
    trainer.collector.shutdown()


def test_resume_after_a_kill_matches_an_uninterrupted_run(tmp_path):
    full = build(tmp_path / "full")
    full.train()
    rng_full = torch.get_rng_state()
    full.collector.shutdown()

    killed = build(tmp_path / "resumed", ckpt_every=5)
    killed.train(max_steps=7)  # checkpoint at 5, then "killed" at 7 (two updates are lost)
    killed.collector.shutdown()
    resumed = build(tmp_path / "resumed", ckpt_every=5)
    resumed.load_checkpoint()
    assert resumed.step == 5 and resumed.bootstrapped
    resumed.train()
    rng_resumed = torch.get_rng_state()
    resumed.collector.shutdown()

    assert resumed.step == full.step == 9
    for name, value in full.actor.state_dict().items():
        assert torch.equal(value, resumed.actor.state_dict()[name]), name
    assert full.collector.summary() == resumed.collector.summary()
    for name in ("random", "video"):
        pa, pb = full.buffer.pools[name], resumed.buffer.pools[name]
        assert list(pa.episodes) == list(pb.episodes) and len(pa.episodes) > 0
        assert torch.equal(pa.frames[:]["pixels"], pb.frames[:]["pixels"])  # same layouts, same rollouts
        assert torch.equal(pa.index[:]["action"], pb.index[:]["action"])
    assert torch.equal(full.buffer.generator.get_state(), resumed.buffer.generator.get_state())
    assert torch.equal(rng_full, rng_resumed)  # the same random draws, in the same order


def test_checkpoint_errors(tmp_path):
    trainer = build(tmp_path)
    with pytest.raises(FileNotFoundError, match="nothing to resume or evaluate"):
        trainer.load_checkpoint()
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "trainer.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        trainer.load_checkpoint()
    trainer.collector.shutdown()
    with pytest.raises(ValueError, match=r"log_every=0 must be an int >= 1"):  # it would fail at the first logged step
        VideoGuidedTrainer(None, None, None, None, log_every=0)


def test_used_up_budget_interrupted_write_and_eval_only_load(tmp_path):
    first = build(tmp_path, time_budget_s=1e-6, ckpt_every=50)
    first.train()  # one update, then the budget is used up: evaluation and checkpoint of the last step
    first.collector.shutdown()
    assert first.step == 1 and (tmp_path / "checkpoints" / "trainer.pt").exists()
    # a kill between save_checkpoint's two renames leaves the only checkpoint in checkpoints.old
    (tmp_path / "checkpoints").rename(tmp_path / "checkpoints.old")
    again = build(tmp_path, time_budget_s=1e-6, ckpt_every=50)
    again.load_checkpoint(replay=False)  # evaluation only: the replay buffer stays on disk
    assert again.step == 1 and all(len(pool.episodes) == 0 for pool in again.buffer.pools.values())
    assert again.train() == first.history and again.step == 1  # nothing more to do: no extra update or evaluation
    with pytest.raises(RuntimeError, match="loaded its checkpoint with replay=False"):
        again.save_checkpoint()  # it would replace the saved buffer with an empty one
    again.collector.shutdown()
    full = build(tmp_path, ckpt_every=50)
    full.load_checkpoint()
    assert sum(len(pool.episodes) for pool in full.buffer.pools.values()) > 0
    full.save_checkpoint()
    assert (tmp_path / "checkpoints" / "trainer.pt").exists() and not (tmp_path / "checkpoints.old").exists()
    full.collector.shutdown()


def test_the_final_evaluation_runs_with_the_exploration_envs_closed_and_a_dead_one_runs_on_resume(tmp_path):
    class Died(Exception):
        pass

    seen = []

    def dies_at_the_end(trainer_box, policy, iteration):  # the final evaluation is killed (out of memory, SIGKILL)
        trainer = trainer_box[0]
        seen.append((iteration, trainer.collector.closed))
        if trainer.step == trainer.total_steps and len(seen) == 3:
            raise Died
        return {"success_rate": 0.5}

    box = []
    first = build(tmp_path, evaluate_fn=lambda p, i: dies_at_the_end(box, p, i), eval_every=3, ckpt_every=4)
    box.append(first)
    with pytest.raises(Died):
        first.train()
    # the evaluations during training see open envs; the final one, closed ones (LIBERO's: a gigabyte each)
    assert seen == [(0, False), (3, False), (6, True)]
    with pytest.raises(RuntimeError, match="collector is shut down"):
        first.collector.collect("random")
    # the last step's checkpoint was written before the final evaluation: a resumed run has every update
    again = build(tmp_path, evaluate_fn=lambda p, i: dies_at_the_end(box, p, i), eval_every=3, ckpt_every=4)
    box[0] = again
    again.load_checkpoint()
    assert again.step == again.total_steps and again.history[-1]["iteration"] == 3
    history = again.train()  # no update: the missing final evaluation, then its history in the checkpoint
    assert again.step == again.total_steps and [h["iteration"] for h in history] == [0, 3, 6] and seen[-1] == (6, True)
    third = build(tmp_path, eval_every=3, ckpt_every=4, evaluate_fn=lambda p, i: pytest.fail("evaluated twice"))
    third.load_checkpoint(replay=False)
    assert third.train() == history  # finished and evaluated: nothing to do
    third.collector.shutdown()


def test_bf16_updates_train_float32_weights(tmp_path):
    trainer = build(tmp_path, precision="bf16")
    assert trainer.autocast_dtype is torch.bfloat16
    trainer.collector.bootstrap(progress=False)
    before = [p.detach().clone() for p in trainer.actor.parameters()]
    metrics = trainer.update()
    assert torch.isfinite(torch.tensor(metrics["loss"])) and metrics["grad_norm"] > 0
    assert all(p.dtype == torch.float32 for p in trainer.actor.parameters())
    assert any(not torch.equal(a, p) for a, p in zip(before, trainer.actor.parameters()))
    trainer.collector.shutdown()
    fp32 = build(tmp_path / "fp32", precision="fp32")
    assert fp32.autocast_dtype is None
    fp32.collector.shutdown()


def test_fp16_updates_scale_the_loss_and_checkpoint_the_scale(tmp_path):
    trainer = build(tmp_path, precision="fp16")
    assert trainer.autocast_dtype is torch.float16 and trainer.scaler.is_enabled()
    trainer.collector.bootstrap(progress=False)
    for _ in range(3):
        metrics = trainer.update()
    assert torch.isfinite(torch.tensor(metrics["loss"])) and all(p.dtype == torch.float32 for p in trainer.actor.parameters())
    state = trainer.state_dict()
    assert state["grad_scaler"]["scale"] == trainer.scaler.get_scale()
    trainer.scaler.update(new_scale=8.0)
    trainer.load_state_dict(state)
    assert trainer.scaler.get_scale() == state["grad_scaler"]["scale"]
    assert build(tmp_path / "fp32", precision="fp32").state_dict()["grad_scaler"] == {}  # nothing unless fp16
    trainer.collector.shutdown()


@pytest.mark.parametrize("how", ["request_stop", "SIGTERM"])
def test_a_requested_stop_checkpoints_that_step_and_resumes_like_an_uninterrupted_run(tmp_path, how):
    import os
    import signal

    full = build(tmp_path / "full")
    full.train()
    rng_full = torch.get_rng_state()
    full.collector.shutdown()

    stopped = build(tmp_path / "stopped", ckpt_every=5)
    update = stopped.update

    def update_then_stop_at_7():
        out = update()
        if stopped.step == 7:  # mid-run, two steps after the periodic checkpoint
            stopped.request_stop() if how == "request_stop" else os.kill(os.getpid(), signal.SIGTERM)
        return out

    stopped.update = update_then_stop_at_7
    handler = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt, match="stopped at step 7"):
        stopped.train()
    assert signal.getsignal(signal.SIGTERM) is handler  # train() puts the handlers back
    stopped.collector.shutdown()
    resumed = build(tmp_path / "stopped", ckpt_every=5)
    resumed.load_checkpoint()
    assert resumed.step == 7  # nothing lost
    resumed.train()
    rng_resumed = torch.get_rng_state()
    resumed.collector.shutdown()
    for name, value in full.actor.state_dict().items():
        assert torch.equal(value, resumed.actor.state_dict()[name]), name
    assert full.collector.summary() == resumed.collector.summary()
    assert torch.equal(rng_full, rng_resumed)
