"""Learning curves of the whole method: success rate vs wall time and vs env frames.

    python bench/learning.py                                   # door-open, oracle video, 2 h
    python bench/learning.py task=handle-press-v3 video=oracle train.minutes=120 out_dir=runs/learning/hp
    python bench/learning.py video=runs/video_models/.../video_model.pt    # a trained video model
    python bench/learning.py ablation=no_video                 # an ablation at the same budget

Runs ``examples/metaworld_door_open.py`` (preset ``small`` unless told otherwise) with a wall-time
budget and an evaluation of 25 episodes every ``train.eval_every`` iterations (a few minutes on 2
cores), then prints the curve as a table and writes it as ``learning_curve.png`` (success rate vs
wall time and vs env frames) in the run folder. Every word is passed on to the example, so any of
its options works here; with ``resume=true`` (or ``eval_only=true``) only the run's own
``config.json`` and the words given count. A new run needs an unused ``out_dir`` (give one per run). ``--print RUN_DIR`` prints the table of a finished (or running) run.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
AGAIN = ("run.resume", "run.eval_only")
DEFAULTS = ["preset=small", "video=oracle", "train.minutes=120", "train.eval_every=2000", "out_dir=runs/learning/door_open_oracle"]


def print_table(history: list[dict]) -> None:
    print(f"{'iteration':>9} {'env frames':>10} {'wall min':>8} {'success %':>9}")
    for h in history:
        print(f"{h['iteration']:>9} {h['frames']:>10} {h['wall_time'] / 60:>8.1f} {100 * h['success_rate']:>9.0f}")


def plot(history: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for ax, x, label in ((axes[0], "wall_time", "wall time (min)"), (axes[1], "frames", "environment frames")):
        xs = [h[x] / 60 if x == "wall_time" else h[x] for h in history]
        ax.plot(xs, [100 * h["success_rate"] for h in history], marker="o")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (%)")
    axes[0].set_ylim(-2, 102)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str]) -> None:
    if argv[:1] == ["--print"]:
        run = Path(argv[1])
        print_table(json.loads((run / "history.json").read_text()))
        return
    spec = importlib.util.spec_from_file_location("metaworld_door_open", ROOT / "examples" / "metaworld_door_open.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)

    def key(word: str) -> str:  # one name per option: out_dir and run.out_dir are the same word
        if "=" not in word:
            raise SystemExit(f"bench/learning.py: {word!r} is not a key=value word (e.g. video=oracle, train.minutes=60)")
        name = word.split("=", 1)[0]
        return example.SHORTHANDS.get(name, name)

    given = {key(w): w for w in argv}
    # A resumed or re-scored run keeps its own config.json: the defaults here would overwrite it (video=oracle, ...).
    again = any(yaml.safe_load(given[k].split("=", 1)[1]) is True for k in AGAIN if k in given)
    words = {key(w): w for w in DEFAULTS if not again or key(w) == "run.out_dir"}
    words.update(given)
    summary = example.main(list(words.values()))
    out = Path(words["run.out_dir"].split("=", 1)[1])
    if "result" in summary:  # eval_only: one evaluation, no curve
        print(f"iteration {summary['iteration']}: success {100 * summary['result']['success_rate']:.0f}% ({summary['eval']['n_episodes']} episodes)")
        return
    history = summary["history"]
    print_table(history)
    cfg = json.loads((out / "config.json").read_text())  # the run's own settings, also when resumed
    title = f"task={cfg['env']['task']} video={cfg['video']['model']} ablation={cfg['run']['ablation']} preset={cfg['run']['preset']}"
    plot(history, out / "learning_curve.png", title)
    print(f"curve: {(out / 'learning_curve.png').resolve()}")


if __name__ == "__main__":
    main(sys.argv[1:])
