"""Ours vs the baselines that use action labels and AVDC's, scored by the same evaluation (the paper's table).

    python examples/compare.py                                   # small preset, door-open + handle-press
    python examples/compare.py tasks=[door-open-v3] minutes=30 seeds=[0,1] out_dir=runs/cmp
    python examples/compare.py ours.results={door-open-v3: runs/learning/door_open_oracle/results.json}
    python examples/compare.py tasks=[door-open-v3] seeds=[0,1] 'ours.results={door-open-v3: [runs/s0/results.json, runs/s1/results.json]}'
    python examples/compare.py methods=[avdc]                    # AVDC's action baseline alone (nothing to train)
    python examples/compare.py video=<subgoal_image_model.pt> methods=[dp_gcbc,ours]   # SuSIE* and Ours w/ SuSIE
    python examples/compare.py env=kitchen tasks=["slide cabinet"] methods=[bc,dp_gcbc,ours] out_dir=runs/cmp_kitchen
    python examples/compare.py env=libero tasks=["put the red mug on the plate"] methods=[bc,ours] out_dir=runs/cmp_libero
    python examples/compare.py env=objectnav methods=[bc,gcbc,mt_bc,ours] out_dir=runs/cmp_nav   # the studio's three targets

For every task: expert demos with actions (the same the video model sees, 20 per task) feed BC,
GCBC, DP BC and DP GCBC, each trained for the same wall-time budget; multi-task BC (mt_bc, the paper's baseline of its
multi-task benchmarks: image and task-text features) trains once per seed on every task's demos, at the same budget,
and is scored on each; ours explores without any
action label (the main example's run, examples/metaworld_door_open.py, from torchrl_vg.experiment); AVDC
trains nothing: it reads actions off the video model's plans through dense flow and the simulator's
depth (torchrl_vg.baselines.AVDCPolicy, the avdc section; Meta-World only). ``env=kitchen`` and ``env=libero`` run the
same on the kitchen's subtasks and the paper's LIBERO tasks (torchrl_vg.experiment.benchmarks: their scripted experts'
demos, their oracles, ours through examples/kitchen.py's or examples/libero_scene.py's config); ``env=objectnav`` on
object navigation's targets (discrete actions: bc, gcbc, mt_bc and ours; ours is examples/objectnav.py's one run per scene, read
per target; its episode length and plan spacing replace Meta-World's). Every method is evaluated by
torchrl_vg.evaluation.evaluate with the same seeds, episodes and video-model goals. Writes
comparison.md / .csv / .png and results.json under out_dir. A baseline whose run folder already
holds an evaluation with the same settings (a call that was stopped, or the same call with more
methods) is not trained again: its eval.json is reused (ours: its results.json, when the run's
config.json is the config this call would give it); other settings there are an error. A baseline stopped mid-training
(Ctrl-C, SIGTERM: it checkpoints where it stops) goes on from there, its budget's minutes already spent counted.
"""

from __future__ import annotations

import functools
import json
import logging
import sys
from pathlib import Path

import torch

from torchrl_vg.baselines import BASELINES, MULTI_TASK_BASELINES, AVDCPolicy, make_baseline, train_baseline
from torchrl_vg.config import load_experiment_config
from torchrl_vg.data import load_expert_episodes
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.experiment.policy import MLP_PRESETS
from torchrl_vg.modules import PRESETS
from torchrl_vg.evaluation import evaluate, write_comparison_table
from torchrl_vg.evaluation.comparison_table import method_names
from torchrl_vg.experiment import check_reusable, run_or_reuse
from torchrl_vg.experiment.benchmarks import Benchmark, benchmark
from torchrl_vg.trainers import checkpoint_folder
from torchrl_vg.video import SubgoalImageModel
from torchrl_vg.video.subgoal_image_model import is_subgoal_image_checkpoint, load_subgoal_image_model
from torchrl_vg.video.training import check_video_model, load_video_model

log = logging.getLogger("compare")
ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "compare.yaml"
SHORTHANDS = {k: f"run.{k}" for k in ("env", "preset", "tasks", "methods", "seeds", "minutes", "video", "out_dir")}
METHODS = (*BASELINES, "avdc", "ours")


def reused_ours(results: dict, seeds: list[int], resolve=lambda task: task) -> dict[tuple[str, int], str]:
    """``ours.results`` as ``{(task, seed): results.json}``: a task names one finished run per seed, a list in ``seeds``'
    order (one path alone when there is one seed), so that two seeds are two runs, never one run counted twice.

    Examples:
        >>> reused_ours({"door-open-v3": ["a.json", "b.json"]}, [0, 1])[("door-open-v3", 1)]
        'b.json'
        >>> reused_ours({"handle-press-v3": "c.json"}, [0])
        {('handle-press-v3', 0): 'c.json'}
        >>> reused_ours({"door-open-v3": "a.json"}, [0, 1])
        Traceback (most recent call last):
        ...
        ValueError: ours.results['door-open-v3'] gives 1 run(s) for the 2 seeds [0, 1]: give one results.json per seed, [run_s0, run_s1, ...]
    """
    if not isinstance(results, dict):
        raise ValueError(f"ours.results={results!r} must map a task to its runs' results.json: ours.results={{door-open-v3: [run_s0, ...]}}")
    out = {}
    for task, paths in results.items():
        if paths is None:  # that task's ours is trained here
            continue
        paths = list(paths) if isinstance(paths, (list, tuple)) else [paths]
        if len(paths) != len(seeds):
            raise ValueError(f"ours.results[{task!r}] gives {len(paths)} run(s) for the {len(seeds)} seeds {seeds}: give one "
                             "results.json per seed, [run_s0, run_s1, ...]")
        out.update({(resolve(task), seed): str(path) for seed, path in zip(seeds, paths)})
    return out


#: the comparison's keys that ours gets, so that it is built and scored as the baselines are (a family's own: Benchmark.shared)
SHARED = {"env": ("image_size", "camera", "max_episode_steps"), "policy": ("preset", "horizon", "n_action_steps", "timestep_spacing"),
          "eval": ("n_episodes", "seed", "steps_per_subgoal", "max_episode_steps", "n_videos")}


def task_rate(results: dict, task_text: str) -> tuple[float, list[dict]]:
    """One task's final success rate and curve in a run's ``results.json``: a multi-task run's (object navigation's
    scene) per-task entries, else its overall rate.

    Examples:
        >>> results = {"final": {"success_rate": 0.5, "go to the duck": 0.2}, "history": [{"step": 9, "success_rate": 0.5, "go to the duck": 0.2}]}
        >>> task_rate(results, "go to the duck")
        (0.2, [{'step': 9, 'success_rate': 0.2, 'go to the duck': 0.2}])
        >>> task_rate(results, "open the door")[0]
        0.5
        >>> task_rate({**results, "exploration": {"go to the duck": {}, "go to the barrel": {}}}, "go to the red box")
        Traceback (most recent call last):
        ...
        ValueError: the run learned ['go to the duck', 'go to the barrel'], not 'go to the red box': give a run that learned it
    """
    final = results["final"]
    learned = list(results.get("exploration", {}))  # a multi-task run's tasks: its overall rate is none of theirs alone
    if len(learned) > 1 and task_text not in final:
        raise ValueError(f"the run learned {learned}, not {task_text!r}: give a run that learned it")
    history = [{**h, "success_rate": h.get(task_text, h["success_rate"])} for h in results.get("history", [])]
    return float(final.get(task_text, final["success_rate"])), history


def run_ours(cfg: dict, bench: Benchmark, task: str, task_text: str, seed: int, out: Path, reuse: str | None = None) -> tuple[float, list[dict]]:
    """Our method as its example runs it (the env family's config file and words), at the same budget, or the finished
    run ``reuse`` names (its results.json); returns ``task``'s final success rate and its evaluation history (a
    multi-task run's: that task's entries, :func:`task_rate`)."""
    if reuse:
        results = json.loads(Path(reuse).read_text())
        log.info("ours on %s: reusing %s (iteration %s)", task, reuse, results["final"].get("iteration"))
        return task_rate(results, task_text)
    r = cfg["run"]
    words = [f"preset={r['preset']}", *bench.ours_words(task), f"video={r['video']}", f"seed={seed}", f"out_dir={out}", f"train.minutes={r['minutes']}"]
    if r["video"] != "oracle":  # the checkpoint plans at the env's size (checked at start-up), not at the preset's model_size
        words.append("video.model_size=null")
    # the sections every method shares, so that ours is built and scored as the baselines are
    words += [f"{section}.{key}={json.dumps(cfg[section][key])}" for section, keys in (bench.shared or SHARED).items() for key in keys]
    words += cfg["ours"]["words"]
    # the main example's run, from the same library parts (reused when an earlier call finished it, resumed when stopped;
    # object navigation: the scene's run, trained for its first target and reused for the others)
    results = run_or_reuse(bench.config, words, **bench.ours_kwargs)
    return task_rate(results, task_text)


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


def run_baseline(cfg: dict, method: str, seed: int, run_dir: Path, settings: dict, targets: dict, video_model, what: str) -> dict:
    """A baseline trained on the demos of ``targets`` (task text -> (env factory, text, action spec, demos); several for a
    multi-task baseline) for the budget, its curve stopped once flat, scored on each target; or the finished run in
    ``run_dir`` with the same ``settings`` (its ``eval/eval.json``); a stopped one (Ctrl-C, SIGTERM: a checkpoint, no
    ``eval.json``) goes on from its checkpoint. Returns ``{"final", "history"}`` (per-task rates by
    text next to the overall ``success_rate`` when there are several targets, :func:`task_rate`). ``what``: the tasks, for the log."""
    r, env_cfg, p, t, e = cfg["run"], cfg["env"], cfg["policy"], cfg["train"], cfg["eval"]
    if (run_dir / "eval" / "eval.json").exists():  # a finished run of an earlier (killed) call
        check_reusable(run_dir / "settings.json", settings)
        log.info("%s on %s (seed %d): reusing %s", method, what, seed, run_dir / "eval" / "eval.json")
        history = json.loads((run_dir / "history.json").read_text()) if (run_dir / "history.json").exists() else []
        return {"final": json.loads((run_dir / "eval" / "eval.json").read_text()), "history": history}
    stopped = checkpoint_folder(run_dir) is not None  # a killed call's: goes on from its checkpoint if made with these settings
    if stopped:
        check_reusable(run_dir / "settings.json", settings, "a stopped run with other settings")
        log.info("%s on %s (seed %d): resuming the stopped run in %s", method, what, seed, run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "settings.json").write_text(json.dumps(settings, indent=2))
    torch.manual_seed(seed)
    action_spec = next(iter(targets.values()))[2]
    baseline = make_baseline(method, action_spec, image_size=env_cfg["image_size"], preset=p["preset"], horizon=p["horizon"],
                             n_action_steps=p["n_action_steps"], timestep_spacing=p["timestep_spacing"],
                             task_texts=list(targets) if method in MULTI_TASK_BASELINES else None)

    def scored(where: Path) -> dict:  # every target on the eval section's layouts; one target: its whole result
        rates = {}
        for i, (text, (make_env, *_)) in enumerate(targets.items()):
            result = evaluate(baseline.policy_for(text), make_env, video_model, task_text=text, n_episodes=e["n_episodes"],
                              max_steps=e["max_episode_steps"], steps_per_subgoal=e["steps_per_subgoal"], seed=e["seed"],
                              n_videos=e["n_videos"], progress=False, out_dir=where if len(targets) == 1 else where / f"task_{i:02d}")
            if len(targets) == 1:
                return result
            rates[text] = result["success_rate"]
        return {"success_rate": sum(rates.values()) / len(rates), **rates}

    demos = [ep for *_, task_demos in targets.values() for ep in task_demos.episodes]
    # its curve: an evaluation every train.eval_every updates, stopped once flat (train.flat_window) or out of budget
    trainer = train_baseline(baseline, demos, steps=t["steps"], batch_size=t["batch_size"], lr=t["lr"], time_budget_s=60 * r["minutes"],
                             out_dir=run_dir, seed=seed, eval_every=t["eval_every"],
                             evaluate_fn=lambda policy, it: scored(run_dir / "eval" / f"iter_{it:06d}"),
                             flat_window=t["flat_window"], flat_points=t["flat_points"], flat_rise=t["flat_rise"], flat_floor=t["flat_floor"], min_steps=t["min_steps"],
                             ckpt_every=t["eval_every"] or 1000, resume=stopped)  # a stop (SIGTERM) also writes one where it stopped
    history = trainer.history
    # its last evaluation is the reported point (else one now, after the last update)
    result = history[-1] if history and history[-1]["step"] == trainer.step else scored(run_dir / "eval")
    (run_dir / "eval").mkdir(parents=True, exist_ok=True)
    (run_dir / "eval" / "eval.json").write_text(json.dumps(result, indent=2, default=str))
    log.info("%s on %s (seed %d): %d updates, success %.0f%%", method, what, seed, trainer.step, 100 * result["success_rate"])
    return {"final": result, "history": history}


def stopping_rule(t: dict) -> str:
    """The table note's sentence on when a baseline stops (the train section's flat-curve keys; none with flat_window 0).

    Examples:
        >>> stopping_rule({"flat_window": 0})
        ''
        >>> stopping_rule({"flat_window": 2, "flat_points": 8, "flat_floor": 10, "flat_rise": None})
        ' Baselines stop when their last 2 evaluations lie within 8 points and average at least 10 % (below it a method trains its whole budget).'
    """
    if not t["flat_window"]:
        return ""
    rule = f" Baselines stop when their last {t['flat_window']} evaluations lie within {t['flat_points']} points"
    if t["flat_floor"]:
        rule += f" and average at least {t['flat_floor']} % (below it a method trains its whole budget)"
    if t["flat_rise"] is not None:
        rule += f", and the last third of their updates' evaluations average at most {t['flat_rise']} points above the middle third's"
    return rule + "."


def plot_curves(curves: dict[str, dict[str, list[list[dict]]]], path: Path, names: dict[str, str]) -> Path:
    """Every method's success rate against its updates, one panel per task (each seed's curve, thin), labelled by ``names``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(task for per_task in curves.values() for task in per_task))
    fig, axes = plt.subplots(1, max(1, len(tasks)), figsize=(4.5 * max(1, len(tasks)), 3.4), squeeze=False, sharey=True)
    for ax, task in zip(axes[0], tasks):
        for i, (method, per_task) in enumerate(curves.items()):
            for k, curve in enumerate(per_task.get(task, [])):
                if curve:
                    ax.plot([h["step"] for h in curve], [100 * h["success_rate"] for h in curve], marker=".", color=f"C{i}",
                            label=names.get(method, method) if k == 0 else None, linewidth=1)
        ax.set_title(task)
        ax.set_xlabel("updates")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success rate (%)")
    axes[0][0].set_ylim(-2, 102)
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_experiment_config(CONFIG, argv, shorthands=SHORTHANDS)
    bench = benchmark(cfg["run"]["env"])
    if bench.compare_words:  # the family's own episode length, plan spacing, policy (object navigation), under the command line
        cfg = load_experiment_config(CONFIG, [*bench.compare_words, *argv], shorthands=SHORTHANDS)
    r, env_cfg, p, t, e = cfg["run"], cfg["env"], cfg["policy"], cfg["train"], cfg["eval"]
    out = Path(r["out_dir"])
    if env_cfg["camera"] == "auto":  # the family's own camera (Meta-World: corner; the kitchen: its free camera)
        env_cfg["camera"] = bench.camera
    if "avdc" in r["methods"] and not bench.avdc:
        raise ValueError(f"methods=[...avdc...]: AVDC's action baseline needs Meta-World's depth and object masks, not env={bench.name}; drop avdc")
    for key in ("tasks", "methods", "seeds"):
        if not isinstance(r[key], list):
            raise ValueError(f"{key}={r[key]!r} must be a list: write {key}=[{r[key]}]")
    # a per-seed list of the wrong length or a missing file fails now, not after the baselines have trained
    reused = reused_ours(cfg["ours"]["results"], r["seeds"], bench.resolve_task)  # door-open names door-open-v3
    missing = sorted({path for path in reused.values() if not Path(path).is_file()})
    if missing:
        raise FileNotFoundError(f"ours.results names runs with no results.json: {missing}; give finished runs' results.json files")
    presets = MLP_PRESETS if bench.discrete else PRESETS  # discrete actions: the single-action policies' sizes (nav_small, ...)
    if p["preset"] not in presets:
        raise ValueError(f"policy.preset={p['preset']!r} is unknown for env={bench.name}; use one of {sorted(presets)}")
    unknown = [m for m in r["methods"] if m not in METHODS]
    if unknown:
        raise ValueError(f"methods {unknown} are unknown; use any of {list(METHODS)}")
    continuous = [m for m in r["methods"] if m.startswith("dp_")]
    if bench.discrete and continuous:
        raise ValueError(f"methods {continuous} predict continuous action chunks and env={bench.name}'s actions are discrete; "
                         "drop them (bc, gcbc, mt_bc and ours run on it)")
    oracle = r["video"] == "oracle"
    if not oracle and not Path(str(r["video"])).is_file():
        raise ValueError(f"video={r['video']!r} is neither oracle nor a file: use oracle, <a checkpoint of examples/train_video_model.py> or <a subgoal image model's (video.kind=susie)>")
    if oracle:
        video_model = bench.oracle(image_size=env_cfg["image_size"], camera=env_cfg["camera"], max_episode_steps=env_cfg["max_episode_steps"])
    else:  # a video model's checkpoint, or a SuSIE-style subgoal image model's (its rows: SuSIE*, Ours w/ SuSIE)
        video_model = (load_subgoal_image_model if is_subgoal_image_checkpoint(r["video"]) else load_video_model)(r["video"])
    subgoal_images = isinstance(video_model, SubgoalImageModel)
    if subgoal_images and "avdc" in r["methods"]:
        raise ValueError(f"methods=[...avdc...] with video={r['video']}: AVDC tracks flow through a video model's frames, not a SuSIE-style "
                         "model's subgoals; drop avdc, or give video=oracle or a video model's checkpoint")
    names = method_names(subgoal_images=subgoal_images)
    # checked now, not in the first evaluation after a baseline's whole budget
    check_video_model(video_model, env_cfg["image_size"], name=f"video={r['video']}",
                      text_fix="compare.py plans with MiniLM text; give a checkpoint trained with it")
    results: dict[str, dict[str, list[float]]] = {m: {} for m in r["methods"]}
    curves: dict[str, dict[str, list[list[dict]]]] = {m: {} for m in r["methods"]}  # evaluation histories (AVDC: none)
    # everything a baseline's result depends on, kept beside its run so that a later call reuses it only if it matches
    # (env only when not Meta-World's: the settings of runs made before it existed stay reusable)
    settings = {"run": {k: r[k] for k in ("preset", "minutes", "video") + (("env",) if bench.name != "metaworld" else ())}, **{k: cfg[k] for k in ("env", "demos", "policy", "train", "eval")}}
    avdc_settings = {"run": {"video": r["video"]}, **{k: cfg[k] for k in ("env", "eval", "avdc")}}  # AVDC trains nothing
    tasks = [bench.resolve_task(t) for t in r["tasks"]]
    targets = {}  # task -> (its env factory, its text, its action spec, its demos)
    for task in tasks:
        make_env = functools.partial(bench.make_env, task, image_size=env_cfg["image_size"], camera=env_cfg["camera"],
                                     max_episode_steps=e["max_episode_steps"], sim_state=oracle)
        probe = make_env()
        task_text, action_spec = probe.task_text, probe.action_spec
        probe.close()
        demo_dir = out / "demos" / task
        if not any(m in BASELINES for m in r["methods"]):
            demos = None  # only the baselines with action labels learn from demos
        elif any(demo_dir.glob("*.npz")):
            demos = load_expert_episodes(demo_dir)  # the folder of this task's demos
        else:
            demos = bench.record_demos(task, cfg["demos"]["n_episodes"], image_size=env_cfg["image_size"], camera=env_cfg["camera"],
                                       seed=r["seeds"][0], max_episode_steps=cfg["demos"]["max_episode_steps"], out_dir=demo_dir)
        targets[task] = (make_env, task_text, action_spec, demos)
    multi_task: dict[tuple[str, int], dict] = {}  # (method, seed) -> {"final", "history"} of a multi-task baseline's one run
    for task, (make_env, task_text, action_spec, demos) in targets.items():
        for seed in r["seeds"]:
            for method in r["methods"]:
                # ours' run is the task's, or the one run that learns it with others (object navigation: its scene's)
                run_dir = out / ((bench.ours_run or str)(task) if method == "ours" else task) / method / f"seed_{seed}"
                log.info("%s on %s (seed %d): %s", method, task, seed, "nothing to train" if method == "avdc" else f"{r['minutes']} min")
                history = []
                if method == "ours":
                    rate, history = run_ours(cfg, bench, task, task_text, seed, run_dir, reused.get((task, seed)))
                elif method in MULTI_TASK_BASELINES:  # one run on every task's demos, trained for the first task, read per task
                    if (method, seed) not in multi_task:
                        every = {targets[k][1]: targets[k] for k in tasks}
                        multi_task[method, seed] = run_baseline(cfg, method, seed, out / "multi_task" / method / f"seed_{seed}",
                                                                {**settings, "tasks": tasks}, every, video_model, f"{len(tasks)} tasks")
                    rate, history = task_rate(multi_task[method, seed], task_text)
                elif method == "avdc":
                    if (run_dir / "eval" / "eval.json").exists():  # a finished run of an earlier (killed) call
                        check_reusable(run_dir / "settings.json", avdc_settings)
                        rate = json.loads((run_dir / "eval" / "eval.json").read_text())["success_rate"]
                    else:
                        run_dir.mkdir(parents=True, exist_ok=True)
                        (run_dir / "settings.json").write_text(json.dumps(avdc_settings, indent=2))
                        rate = run_avdc(cfg, task, seed, video_model, run_dir)
                else:
                    rate, history = task_rate(run_baseline(cfg, method, seed, run_dir, settings, {task_text: targets[task]}, video_model, task), task_text)
                results[method].setdefault(task, []).append(rate)
                curves[method].setdefault(task, []).append([{k: h[k] for k in ("step", "wall_time", "success_rate")} for h in history])
                (out / "results.json").write_text(json.dumps({"config": cfg, "results": results, "curves": curves}, indent=2, default=str))
    note = f"Budget: {r['minutes']} min of training per method, task and seed on this machine; video goals: {r['video']}; preset {r['preset']}."
    if any(m in MULTI_TASK_BASELINES for m in r["methods"]):
        note += (f" Multi-task BC: one run per seed on the demos of all {len(tasks)} tasks, at the same budget (MiniLM task-text features;"
                 " its budget also pays every task's evaluations).")
    if "avdc" in r["methods"]:
        note += f" AVDC trains nothing (flow {cfg['avdc']['flow']}, depth and object masks from the simulator)."
    if reused:
        note += " Ours reused finished runs at their own budget (" + "; ".join(f"{task}, seed {seed}: {path}" for (task, seed), path in reused.items()) + ")."
    spent = {m: [c[-1] for per_seed in per_task.values() for c in per_seed if c] for m, per_task in curves.items()}
    note += " Updates and training minutes at the reported point (mean over tasks and seeds): " + ", ".join(
        f"{names.get(m, m)} {sum(h['step'] for h in ends) / len(ends):,.0f} / {sum(h['wall_time'] for h in ends) / len(ends) / 60:.0f} min"
        for m, ends in spent.items() if ends) + "." + stopping_rule(t)
    paths = write_comparison_table(results, out, note=note, names=names)
    plot_curves(curves, out / "comparison_curves.png", names)
    log.info("table: %s (csv %s, plot %s, curves %s)", paths["md"].resolve(), paths["csv"].resolve(), paths["png"].resolve(),
             (out / "comparison_curves.png").resolve())
    print(paths["md"].read_text())
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
