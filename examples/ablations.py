"""The paper's ablations and sweeps in one command: a table of success rates and the exploration curves (Fig. 9).

    python examples/ablations.py                                        # small preset, oracle plans, 2 tasks x 2 seeds
    python examples/ablations.py tasks=[door-open-v3] variants=[full,wo_rand,wo_video] seeds=[0] minutes=60
    python examples/ablations.py video=trained out_dir=runs/ablations_trained

Every variant (configs/ablations.yaml: the full method, w/o rand, w/o video, w/o extra rand, single action, and
sweeps of q_v and of the policy's horizon) is the main example's run (examples/metaworld_door_open.py, from
torchrl_vg.experiment) with the same preset, video model, seed and budget plus the variant's words; none uses an action
label. A run an earlier call finished is reused, a stopped one resumed. Writes ablations.md / .csv / .png (success of
the last evaluation, mean ± std over seeds) and ablations_exploration.png (successful video-guided episodes against
video-guided episodes, per task, mean over seeds) under out_dir, and results.json.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from torchrl_vg.config import load_experiment_config
from torchrl_vg.evaluation import write_comparison_table
from torchrl_vg.experiment import run_or_reuse

log = logging.getLogger("ablations")
ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "ablations.yaml"
OURS_CONFIG = ROOT / "configs" / "metaworld_door_open.yaml"  # the main example's
SHORTHANDS = {k: f"run.{k}" for k in ("preset", "tasks", "variants", "seeds", "minutes", "video", "out_dir")}


def plot_exploration(curves: dict[str, dict[str, list[list[bool]]]], labels: dict[str, str], path: Path) -> Path:
    """Cumulative successful video-guided episodes against video-guided episodes, one panel per task, one line per
    variant (the mean over its seeds, up to the fewest episodes of any seed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(task for per_task in curves.values() for task in per_task))
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for variant, per_task in curves.items():
            runs = per_task.get(task, [])
            n = min((len(r) for r in runs), default=0)
            if n == 0:
                continue  # no video-guided episode (w/o video)
            mean = [sum(sum(r[: k + 1]) for r in runs) / len(runs) for k in range(n)]
            ax.plot(range(1, n + 1), mean, label=labels.get(variant, variant))
        ax.set_title(task)
        ax.set_xlabel("video-guided episodes")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("successful ones (cumulative)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def spent_sentence(spent: dict[str, list[dict]], curves: dict[str, dict[str, list[list[bool]]]], labels: dict[str, str]) -> str:
    """What each variant's wall-time budget bought (iterations, env frames, minutes at its last evaluation, mean over
    tasks and seeds) and how many of its video-guided episodes succeeded: the variants differ in updates per minute
    (w/o video collects no plans), so a reader needs both beside the table.

    Examples:
        >>> spent_sentence({"full": [{"iteration": 4000, "frames": 35000, "wall_time": 3600}]}, {"full": {"t": [[True, False]]}}, {"full": "Ours"})
        'At the last evaluation (mean over tasks and seeds): Ours 4,000 iterations, 35,000 frames, 60 min, 1 of 2 video-guided episodes succeeded.'
    """
    parts = []
    for variant, ends in spent.items():
        if not ends:
            continue
        mean = {k: sum(e[k] for e in ends) / len(ends) for k in ("iteration", "frames", "wall_time")}
        episodes = [ok for per_seed in curves.get(variant, {}).values() for run in per_seed for ok in run]
        explored = f", {sum(episodes)} of {len(episodes)} video-guided episodes succeeded" if episodes else ", no video-guided episode"
        parts.append(f"{labels.get(variant, variant)} {mean['iteration']:,.0f} iterations, {mean['frames']:,.0f} frames, "
                     f"{mean['wall_time'] / 60:.0f} min{explored}")
    return "At the last evaluation (mean over tasks and seeds): " + "; ".join(parts) + "." if parts else ""


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_experiment_config(CONFIG, argv, shorthands=SHORTHANDS)
    r, variants = cfg["run"], cfg["variants"]
    for key in ("tasks", "variants", "seeds", "words"):
        if not isinstance(r[key], list):
            raise ValueError(f"{key}={r[key]!r} must be a list: write {key}=[{r[key]}]")
    unknown = [v for v in r["variants"] if v not in variants]
    if unknown:
        raise ValueError(f"variants {unknown} are unknown; use any of {list(variants)} (or add one to the variants section)")
    out = Path(r["out_dir"])
    results: dict[str, dict[str, list[float]]] = {v: {} for v in r["variants"]}
    curves: dict[str, dict[str, list[list[bool]]]] = {v: {} for v in r["variants"]}
    spent: dict[str, list[dict]] = {v: [] for v in r["variants"]}  # each run's last evaluation: its iterations, frames, wall time
    for task in r["tasks"]:
        for seed in r["seeds"]:
            for variant in r["variants"]:
                words = [f"preset={r['preset']}", f"task={task}", f"video={r['video']}", f"seed={seed}", f"out_dir={out / task / variant / f'seed_{seed}'}"]
                words += [f"train.minutes={r['minutes']}"] if r["minutes"] is not None else []
                words += [*r["words"], *variants[variant]["words"]]
                log.info("%s on %s (seed %d): %s", variant, task, seed, " ".join(words))
                run = run_or_reuse(OURS_CONFIG, words)
                results[variant].setdefault(task, []).append(float(run["final"]["success_rate"]) if run["final"] else 0.0)
                curve = next(iter(run.get("exploration_curve", {}).values()), [])
                curves[variant].setdefault(task, []).append([bool(ok) for _, ok in curve])
                if run["final"]:
                    spent[variant].append({k: run["final"][k] for k in ("iteration", "frames", "wall_time")})
                (out / "results.json").write_text(json.dumps({"config": cfg, "results": results, "exploration": curves}, indent=2))
    labels = {v: variants[v]["label"] for v in r["variants"]}
    minutes = f"{r['minutes']} min of policy training" if r["minutes"] is not None else "the preset's budget"
    note = f"Every run: the main example at preset {r['preset']}, video={r['video']}, {minutes}, seeds {r['seeds']}; no action labels."
    note += " " + spent_sentence(spent, curves, labels)
    paths = write_comparison_table(results, out, names=labels, stem="ablations", note=note,
                                   caption="Success rate (%) at the last evaluation; mean ± std over seeds where there are several.")
    plot = plot_exploration(curves, labels, out / "ablations_exploration.png")
    log.info("table: %s (csv %s, plot %s); exploration: %s", paths["md"].resolve(), paths["csv"].resolve(), paths["png"].resolve(), plot.resolve())
    print(paths["md"].read_text())
    return {"results": results, "exploration": curves}


if __name__ == "__main__":
    main(sys.argv[1:])
