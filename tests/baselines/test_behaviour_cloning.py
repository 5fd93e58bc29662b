import functools
import importlib.util
import json
import os
import signal
from pathlib import Path

import pytest
import torch

from torchrl_vg.baselines import BASELINES, MULTI_TASK_BASELINES, make_baseline, train_baseline
from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.data import record_expert_episodes
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.evaluation import evaluate
from torchrl_vg.video import OracleVideoModel

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.metaworld


@pytest.fixture(scope="module")
def demos():
    return record_expert_episodes("handle-press-v3", 2, image_size=32, seed=0, keep_actions=True, progress=False)


@pytest.mark.parametrize("name", BASELINES)
def test_each_baseline_trains_on_demos_and_evaluates_through_the_shared_path(name, demos, tmp_path):
    torch.manual_seed(0)
    spec = make_metaworld_env("handle-press-v3", image_size=32).action_spec
    text = "press the handle down"
    baseline = make_baseline(name, spec, image_size=32, horizon=8, n_action_steps=4, task_texts=[text] if name in MULTI_TASK_BASELINES else None)
    assert baseline.actor.goal_conditioned == name.endswith("gcbc")
    before = {k: v.clone() for k, v in baseline.actor.state_dict().items()}
    trainer = train_baseline(baseline, demos.episodes, steps=4, batch_size=8, out_dir=tmp_path, progress=False)
    assert trainer.step == 4 and trainer.frames() == 0  # offline: nothing collected
    assert trainer.buffer.horizon == 8  # the goal distance asked for, also of the single-action baselines (no horizon of their own)
    assert any(not torch.equal(before[k], v) for k, v in baseline.actor.state_dict().items())
    make = functools.partial(make_metaworld_env, "handle-press-v3", image_size=32, max_episode_steps=16, sim_state=True, state="full")
    result = evaluate(baseline.policy_for(text), make, OracleVideoModel(image_size=32), task_text=text,
                      n_episodes=1, max_steps=16, seed=0, progress=False)
    assert result["n_episodes"] == 1 and 0.0 <= result["success_rate"] <= 1.0 and result["episode_steps"][0] <= 16


def test_demos_without_actions_are_refused(tmp_path):
    demos = record_expert_episodes("handle-press-v3", 1, image_size=32, seed=0, progress=False)
    baseline = make_baseline("bc", make_metaworld_env("handle-press-v3", image_size=32).action_spec, image_size=32)
    with pytest.raises(ValueError, match="keep_actions=True"):
        train_baseline(baseline, demos.episodes, steps=1, out_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="baseline 'dp' is unknown"):
        make_baseline("dp", None, image_size=32)


def test_compare_smoke_writes_the_table(tmp_path, caplog):
    spec = importlib.util.spec_from_file_location("compare", ROOT / "examples" / "compare.py")
    compare = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(compare)
    shared = ["policy.n_action_steps=4", "eval.steps_per_subgoal=5"]  # not the main example's smoke values: they must reach ours
    results = compare.main(["preset=smoke", "methods=[bc,dp_gcbc,ours]", f"out_dir={tmp_path}", *shared])
    assert set(results) == {"bc", "dp_gcbc", "ours"} and all(len(r["handle-press-v3"]) == 1 for r in results.values())
    table = (tmp_path / "comparison.md").read_text().splitlines()
    assert table[0] == "| method | handle-press-v3 | overall |"
    assert table[2].startswith("| BC* |") and table[4].startswith("| Ours |")
    assert (tmp_path / "comparison.png").stat().st_size > 1000
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["results"]["ours"]["handle-press-v3"][0] >= 0.0
    bc_curve = saved["curves"]["bc"]["handle-press-v3"][0]  # evaluated every 2 of its 3 updates, and at its end
    assert [h["step"] for h in bc_curve] == [2, 3] and bc_curve[-1]["success_rate"] == results["bc"]["handle-press-v3"][0]
    assert len(saved["curves"]["ours"]["handle-press-v3"][0]) >= 1 and (tmp_path / "comparison_curves.png").stat().st_size > 1000
    assert "Updates and training minutes at the reported point" in "\n".join(table)
    ours = json.loads((tmp_path / "handle-press-v3" / "ours" / "seed_0" / "config.json").read_text())
    assert (ours["policy"]["n_action_steps"], ours["eval"]["steps_per_subgoal"], ours["eval"]["n_videos"]) == (4, 5, 0)
    # a second call finds the baseline's finished evaluation and does not train it again
    with caplog.at_level("INFO"):
        again = compare.main(["preset=smoke", "methods=[bc,ours]", f"out_dir={tmp_path}", *shared])
    assert again["bc"] == results["bc"] and "bc on handle-press-v3 (seed 0): reusing" in caplog.text
    assert again["ours"] == results["ours"] and "reusing the finished run" in caplog.text and "ours/seed_0" in caplog.text
    with pytest.raises(ValueError, match=r"holds a finished run with another config \(eval differ\)"):
        compare.main(["preset=smoke", "methods=[ours]", "eval.n_episodes=3", f"out_dir={tmp_path}", *shared])
    with pytest.raises(ValueError, match=r"holds a finished run with other settings \(run differ\)"):
        compare.main(["preset=smoke", "methods=[bc]", "minutes=0.06", f"out_dir={tmp_path}", *shared])


def test_demo_ends_are_padded_so_that_chunks_start_in_the_last_steps():
    """Diffusion Policy's end padding: with it, chunks start at every step of a demo (the last ones repeat its last
    action, their goal is its last frame); without it, none starts in the last horizon - 1 steps."""
    from torchrl_vg.baselines import demo_replay_buffer
    from torchrl_vg.data import ExpertEpisode

    frames = torch.arange(7, dtype=torch.uint8).view(7, 1, 1, 1).expand(7, 3, 4, 4).contiguous()
    ep = ExpertEpisode(frames, "t", "task", torch.arange(6.0).view(6, 1).expand(6, 4).contiguous())
    firsts = {}
    for pad in (True, False):
        batch = demo_replay_buffer([ep], horizon=4, batch_size=256, seed=0, pad_end=pad).sample()
        firsts[pad] = set(batch["action_chunk"][:, 0, 0].tolist())
        if pad:
            last = batch["action_chunk"][batch["action_chunk"][:, 0, 0] == 5.0]
            assert len(last) and (last == 5.0).all()  # the last real action, then its repeats
            assert (batch["goal_pixels"][batch["action_chunk"][:, 0, 0] == 5.0] == 6).all()  # the goal: the last frame
    assert firsts[True] == {0.0, 1.0, 2.0, 3.0, 4.0, 5.0} and firsts[False] == {0.0, 1.0, 2.0}


def test_multi_task_bc_tells_the_tasks_apart_by_their_text_alone(tmp_path):
    """mt_bc: two tasks whose frames are identical and whose actions are opposite can only be told apart by the task text's
    feature; after training, each task's policy gives its own action (a BC without the text would give their mean, 0)."""
    torch.manual_seed(0)
    frames = torch.full((9, 3, 32, 32), 100, dtype=torch.uint8)
    ups = [ExpertEpisode(frames, "a", "push the block up", torch.full((8, 4), 0.5)) for _ in range(2)]
    downs = [ExpertEpisode(frames, "b", "push the block down", torch.full((8, 4), -0.5)) for _ in range(2)]
    spec = make_metaworld_env("handle-press-v3", image_size=32).action_spec
    texts = ["push the block down", "push the block up"]  # ids in this order, whatever the demos' order
    baseline = make_baseline("mt_bc", spec, image_size=32, task_texts=texts)
    train_baseline(baseline, ups + downs, steps=60, batch_size=16, lr=3e-3, out_dir=tmp_path, progress=False)
    from tensordict import TensorDict

    obs = TensorDict({"pixels": frames[0]}, [])
    up, down = (baseline.policy_for(t)(obs.clone())["action"] for t in ("push the block up", "push the block down"))
    assert up.mean() > 0.3 and down.mean() < -0.3, (up, down)
    with pytest.raises(ValueError, match="not on 'open the door'"):
        baseline.policy_for("open the door")
    with pytest.raises(ValueError, match="give task_texts"):
        make_baseline("mt_bc", spec, image_size=32)


def test_a_stopped_baseline_resumes_to_the_weights_of_an_uninterrupted_run(demos, tmp_path):
    """train_baseline(resume=True) from a checkpoint taken at update 2 reaches, at update 4, the weights of 4 updates in one go."""
    spec = make_metaworld_env("handle-press-v3", image_size=32).action_spec

    def trained(out, steps, **kwargs):
        torch.manual_seed(0)
        baseline = make_baseline("dp_bc", spec, image_size=32, horizon=8, n_action_steps=4)
        trainer = train_baseline(baseline, demos.episodes, steps=steps, batch_size=4, out_dir=out, progress=False, ckpt_every=2, **kwargs)
        return trainer, baseline

    whole, once = trained(tmp_path / "whole", 4)
    _, _ = trained(tmp_path / "split", 2)
    again, split = trained(tmp_path / "split", 4, resume=True)
    assert whole.step == again.step == 4
    assert all(torch.equal(v, split.actor.state_dict()[k]) for k, v in once.actor.state_dict().items())


def test_a_stop_asked_in_the_evaluation_that_flattens_the_curve_still_stops(demos, tmp_path):
    """SIGTERM during the evaluation that ends a baseline's training (its flat curve) raises with a checkpoint there; the
    resumed baseline is done at once (no update more): the stop is not lost, so that the caller (compare.py) stops too."""
    spec = make_metaworld_env("handle-press-v3", image_size=32).action_spec
    evaluations = []

    def evaluate_fn(policy, iteration):
        evaluations.append(iteration)
        if len(evaluations) == 2:  # the evaluation after which the last two agree: the curve is flat
            os.kill(os.getpid(), signal.SIGTERM)
        return {"success_rate": 0.5}

    def run(**kwargs):
        torch.manual_seed(0)
        baseline = make_baseline("bc", spec, image_size=32, horizon=8)
        return train_baseline(baseline, demos.episodes, steps=10, batch_size=4, out_dir=tmp_path, progress=False, evaluate_fn=evaluate_fn,
                              eval_every=2, flat_window=2, ckpt_every=2, **kwargs)

    with pytest.raises(KeyboardInterrupt, match="stopped at step 4"):
        run()
    again = run(resume=True)
    assert again.step == 4 and len(evaluations) == 2 and [h["success_rate"] for h in again.history] == [0.5, 0.5]
