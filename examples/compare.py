"""Ours vs the baselines that use action labels and AVDC's, scored by the same evaluation (the paper's table).

    python examples/compare.py                                   # small preset, door-open + handle-press
    python examples/compare.py tasks=[door-open-v3] minutes=30 seeds=[0,1] out_dir=runs/cmp
    python examples/compare.py ours.results={door-open-v3: runs/learning/door_open_oracle/results.json}
    python examples/compare.py methods=[avdc]                    # AVDC's action baseline alone (nothing to train)

For every task: expert demos with actions (the same the video model sees, 20 per task) feed BC,
GCBC, DP BC and DP GCBC, each trained for the same wall-time budget; ours explores without any
action label (the main example's run, examples/metaworld_door_open.py, from torchrl_vg.experiment); AVDC
trains nothing: it reads actions off the video model's plans through dense flow and the simulator's
depth (torchrl_vg.baselines.AVDCPolicy, the avdc section). Every method is evaluated by
torchrl_vg.evaluation.evaluate with the same seeds, episodes and video-model goals. Writes
comparison.md / .csv / .png and results.json under out_dir. A baseline whose run folder already
holds an evaluation with the same settings (a call that was stopped, or the same call with more
methods) is not trained again: its eval.json is reused (ours: its results.json, when the run's
config.json is the config this call would give it); other settings there are an error.
"""

from __future__ import annotations

import functools
import json
import logging
import sys
from pathlib import Path

import torch

from torchrl_vg.baselines import BASELINES, AVDCPolicy, make_baseline, train_baseline
from torchrl_vg.config import load_experiment_config
from torchrl_vg.data import load_expert_episodes, record_expert_episodes
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.modules import PRESETS
from torchrl_vg.evaluation import evaluate, write_comparison_table
from torchrl_vg.experiment import check_reusable, run_or_reuse
from torchrl_vg.video import OracleVideoModel
from torchrl_vg.video.training import check_video_model, load_video_model

log = logging.getLogger("compare")
ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "compare.yaml"
OURS_CONFIG = ROOT / "configs" / "metaworld_door_open.yaml"  # the main example's
SHORTHANDS = {k: f"run.{k}" for k in ("preset", "tasks", "methods", "seeds", "minutes", "video", "out_dir")}
METHODS = (*BASELINES, "avdc", "ours")


def run_ours(cfg: dict, task: str, seed: int, out: Path) -> float:
    """Our method as the main example runs it (its config file and words), at the same budget; returns its final success rate."""
    reuse = cfg["ours"]["results"].get(task)
    if reuse:
        final = json.loads(Path(reuse).read_text())["final"]
        log.info("ours on %s: reusing %s (iteration %s)", task, reuse, final.get("iteration"))
        return float(final["success_rate"])
    r = cfg["run"]
    words = [f"preset={r['preset']}", f"task={task}", f"video={r['video']}", f"seed={seed}", f"out_dir={out}", f"train.minutes={r['minutes']}"]
    # the sections every method shares, so that ours is built and scored as the baselines are
    shared = {"env": ("image_size", "camera", "max_episode_steps"), "policy": ("preset", "horizon", "n_action_steps"),
              "eval": ("n_episodes", "seed", "steps_per_subgoal", "max_episode_steps", "n_videos")}
    words += [f"{section}.{key}={json.dumps(cfg[section][key])}" for section, keys in shared.items() for key in keys]
    words += cfg["ours"]["words"]
    # the main example's run, from the same library parts (reused when an earlier call finished it, resumed when stopped)
    return float(run_or_reuse(OURS_CONFIG, words)["final"]["success_rate"])


def run_avdc(cfg: dict, task: str, seed: int, video_model, out: Path) -> float:
    """AVDC's action baseline: no training; the env also gives the hand position and the simulator state
    (depth and the object's mask come from it); returns its success rate."""
    env_cfg, e, a = cfg["env"], cfg["eval"], cfg["avdc"]
    make_env = functools.partial(make_metaworld_env, task, image_size=env_cfg["image_size"], camera=env_cfg["camera"],
                                 max_episode_steps=e["max_episode_steps"], sim_state=True, state="full")
    policy = AVDCPolicy(video_model, task, image_size=env_cfg["image_size"], camera=env_cfg["camera"], flow=a["flow"],
                        prior=a["prior"], plan_timeout=a["plan_timeout"], max_replans=a["max_replans"], seed=seed)
    try:
        result = evaluate(policy, make_env, policy.video_model, task_text=policy.task_text, n_episodes=e["n_episodes"],
                          max_steps=e["max_episode_steps"], steps_per_subgoal=e["steps_per_subgoal"], seed=e["seed"],
                          n_videos=e["n_videos"], out_dir=out / "eval")
    finally:
        policy.close()
    log.info("avdc on %s: %d plans, success %.0f%%", task, policy.n_plans, 100 * result["success_rate"])
    return result["success_rate"]


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_experiment_config(CONFIG, argv, shorthands=SHORTHANDS)
    r, env_cfg, p, t, e = cfg["run"], cfg["env"], cfg["policy"], cfg["train"], cfg["eval"]
    out = Path(r["out_dir"])
    for key in ("tasks", "methods", "seeds"):
        if not isinstance(r[key], list):
            raise ValueError(f"{key}={r[key]!r} must be a list: write {key}=[{r[key]}]")
    if p["preset"] not in PRESETS:
        raise ValueError(f"policy.preset={p['preset']!r} is unknown; use one of {sorted(PRESETS)}")
    unknown = [m for m in r["methods"] if m not in METHODS]
    if unknown:
        raise ValueError(f"methods {unknown} are unknown; use any of {list(METHODS)}")
    oracle = r["video"] == "oracle"
    if not oracle and not Path(str(r["video"])).is_file():
        raise ValueError(f"video={r['video']!r} is neither oracle nor a file: use oracle or <a checkpoint of examples/train_video_model.py>")
    video_model = OracleVideoModel(image_size=env_cfg["image_size"], camera=env_cfg["camera"]) if oracle else load_video_model(r["video"])
    # checked now, not in the first evaluation after a baseline's whole budget
    check_video_model(video_model, env_cfg["image_size"], name=f"video={r['video']}",
                      text_fix="compare.py plans with MiniLM text; give a checkpoint trained with it")
    results: dict[str, dict[str, list[float]]] = {m: {} for m in r["methods"]}
    # everything a baseline's result depends on, kept beside its run so that a later call reuses it only if it matches
    settings = {"run": {k: r[k] for k in ("preset", "minutes", "video")}, **{k: cfg[k] for k in ("env", "demos", "policy", "train", "eval")}}
    avdc_settings = {"run": {"video": r["video"]}, **{k: cfg[k] for k in ("env", "eval", "avdc")}}  # AVDC trains nothing
    for task in r["tasks"]:
        make_env = functools.partial(make_metaworld_env, task, image_size=env_cfg["image_size"], camera=env_cfg["camera"],
                                     max_episode_steps=e["max_episode_steps"], sim_state=oracle, state="full" if oracle else None)
        probe = make_env()
        task_text, action_spec = probe.task_text, probe.action_spec
        probe.close()
        demo_dir = out / "demos" / task
        if not any(m in BASELINES for m in r["methods"]):
            demos = None  # only the baselines with action labels learn from demos
        elif any(demo_dir.glob("*.npz")):
            demos = load_expert_episodes(demo_dir, task=task)
        else:
            demos = record_expert_episodes(task, cfg["demos"]["n_episodes"], image_size=env_cfg["image_size"], camera=env_cfg["camera"],
                                           seed=r["seeds"][0], keep_actions=True, max_episode_steps=cfg["demos"]["max_episode_steps"], out_dir=demo_dir)
        for seed in r["seeds"]:
            for method in r["methods"]:
                run_dir = out / task / method / f"seed_{seed}"
                log.info("%s on %s (seed %d): %s", method, task, seed, "nothing to train" if method == "avdc" else f"{r['minutes']} min")
                if method == "ours":
                    rate = run_ours(cfg, task, seed, run_dir)
                elif (run_dir / "eval" / "eval.json").exists():  # a finished run of an earlier (killed) call
                    check_reusable(run_dir / "settings.json", avdc_settings if method == "avdc" else settings)
                    rate = json.loads((run_dir / "eval" / "eval.json").read_text())["success_rate"]
                    log.info("%s on %s (seed %d): reusing %s", method, task, seed, run_dir / "eval" / "eval.json")
                elif method == "avdc":
                    run_dir.mkdir(parents=True, exist_ok=True)
                    (run_dir / "settings.json").write_text(json.dumps(avdc_settings, indent=2))
                    rate = run_avdc(cfg, task, seed, video_model, run_dir)
                else:
                    run_dir.mkdir(parents=True, exist_ok=True)
                    (run_dir / "settings.json").write_text(json.dumps(settings, indent=2))
                    torch.manual_seed(seed)
                    baseline = make_baseline(method, action_spec, image_size=env_cfg["image_size"], preset=p["preset"],
                                             horizon=p["horizon"], n_action_steps=p["n_action_steps"])
                    trainer = train_baseline(baseline, demos.episodes, steps=t["steps"], batch_size=t["batch_size"], lr=t["lr"],
                                             time_budget_s=60 * r["minutes"], out_dir=run_dir, seed=seed)
                    result = evaluate(baseline.env_policy, make_env, video_model, task_text=task_text, n_episodes=e["n_episodes"],
                                      max_steps=e["max_episode_steps"], steps_per_subgoal=e["steps_per_subgoal"], seed=e["seed"],
                                      n_videos=e["n_videos"], out_dir=run_dir / "eval")
                    rate = result["success_rate"]
                    log.info("%s on %s: %d updates, success %.0f%%", method, task, trainer.step, 100 * rate)
                results[method].setdefault(task, []).append(rate)
                (out / "results.json").write_text(json.dumps({"config": cfg, "results": results}, indent=2))
    note = f"Budget: {r['minutes']} min of training per method, task and seed on this machine; video goals: {r['video']}; preset {r['preset']}."
    if "avdc" in r["methods"]:
        note += f" AVDC trains nothing (flow {cfg['avdc']['flow']}, depth and object masks from the simulator)."
    if cfg["ours"]["results"]:
        reused = ", ".join(f"{t}: {p}" for t, p in cfg["ours"]["results"].items())
        note += f" Ours reused finished runs at their own budget ({reused})."
    paths = write_comparison_table(results, out, note=note)
    log.info("table: %s (csv %s, plot %s)", paths["md"].resolve(), paths["csv"].resolve(), paths["png"].resolve())
    print(paths["md"].read_text())
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
