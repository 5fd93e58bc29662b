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
``config.json`` and the words given count. A new run needs an unused ``out_dir`` (give one per run).

    python bench/learning.py --print RUN_DIR                   # the table of a finished (or running) run
    python bench/learning.py --print RUN_A RUN_B [--plot P.png]   # runs side by side (e.g. seeds), mean +- std

With several runs, the evaluations are lined up by iteration (the same ``train.eval_every`` gives the
same iterations; a budget's end has a row of its own) and each row ends with the mean +- std over the
runs evaluated there; the last lines give each run's best and final success and their mean +- std.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

from _example import load_example  # bench/ is on sys.path when a bench runs as a script

from torchrl_vg.config import HELP_WORDS

AGAIN = ("run.resume", "run.eval_only")
DEFAULTS = ["preset=small", "video=oracle", "train.minutes=120", "train.eval_every=2000", "out_dir=runs/learning/door_open_oracle"]


def print_table(history: list[dict]) -> None:
    print(f"{'iteration':>9} {'env frames':>10} {'wall min':>8} {'success %':>9}")
    for h in history:
        print(f"{h['iteration']:>9} {h['frames']:>10} {h['wall_time'] / 60:>8.1f} {100 * h['success_rate']:>9.0f}")


def print_runs(histories: dict[str, list[dict]]) -> None:
    """Several runs' evaluations (run name -> history) side by side by iteration, with the mean +- std of each row."""
    from torchrl_vg.evaluation import mean_std  # here: a table alone needs no torch
    for i, run in enumerate(histories):
        print(f"run {i}: {run}")
    print(f"{'iteration':>9} " + " ".join(f"{f'run {i} % (min)':>14}" for i in range(len(histories))) + f" {'mean +- std %':>14}")
    by_iteration = [{p["iteration"]: p for p in h} for h in histories.values()]
    for iteration in sorted(set().union(*by_iteration)):  # a budget's end (or a resume) adds a row of its own
        points = [h.get(iteration) for h in by_iteration]
        cells = [f"{100 * p['success_rate']:>6.0f} ({p['wall_time'] / 60:>5.1f})" if p else f"{'-':>14}" for p in points]
        mean, std = mean_std([p["success_rate"] for p in points if p is not None])
        print(f"{iteration:>9} " + " ".join(f"{c:>14}" for c in cells) + f" {f'{100 * mean:.0f} +- {100 * std:.0f}':>14}")
    for name, pick in (("best", max), ("final", lambda rates: rates[-1])):
        rates = [pick([p["success_rate"] for p in h]) for h in histories.values()]
        mean, std = mean_std(rates)
        print(f"{name}: " + " / ".join(f"{100 * r:.0f}" for r in rates) + f" %, mean {100 * mean:.0f} +- {100 * std:.0f} %")


def plot(histories: dict[str, list[dict]], path: Path, title: str | None = None) -> None:
    """Success vs wall time and vs env frames of one run or several (label -> history; a legend when several)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for label, history in histories.items():
        for ax, x in ((axes[0], "wall_time"), (axes[1], "frames")):
            xs = [h[x] / 60 if x == "wall_time" else h[x] for h in history]
            ax.plot(xs, [100 * h["success_rate"] for h in history], marker="o", label=label)
    axes[0].set_xlabel("wall time (min)")
    axes[1].set_xlabel("environment frames")
    axes[0].set_ylabel("success rate (%)")
    axes[0].set_ylim(-2, 102)
    for ax in axes:
        ax.grid(alpha=0.3)
    if len(histories) > 1:
        axes[1].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str]) -> None:
    if argv[:1] == ["--print"]:
        args, png = argv[1:], None
        if "--plot" in args:
            at = args.index("--plot")
            if at + 1 >= len(args):
                raise SystemExit("bench/learning.py: --plot needs a PNG path, e.g. --plot runs/learning/seeds.png")
            png, args = Path(args[at + 1]), args[:at] + args[at + 2 :]
        runs = [Path(a) for a in args]
        missing = [str(r) for r in runs if not (r / "history.json").exists()]
        if not runs or missing:
            raise SystemExit(f"bench/learning.py --print: no history.json in {missing or 'no run folder given'}; give run folders of this bench")
        histories = {str(run): json.loads((run / "history.json").read_text()) for run in runs}
        if len(runs) == 1:
            print_table(histories[str(runs[0])])
        else:
            print_runs(histories)
        if png is not None:
            plot({Path(run).name: h for run, h in histories.items()}, png)
            print(f"curves: {png.resolve()}")
        return
    example = load_example()
    from torchrl_vg.experiment import SHORTHANDS  # here: a table alone needs no torch

    if any(word in HELP_WORDS for word in argv):
        print(__doc__)
        example.main(["--help"])  # the example's options (its config file); exits

    def key(word: str) -> str:  # one name per option: out_dir and run.out_dir are the same word
        if "=" not in word:
            raise SystemExit(f"bench/learning.py: {word!r} is not a key=value word (e.g. video=oracle, train.minutes=60)")
        name = word.split("=", 1)[0]
        return SHORTHANDS.get(name, name)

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
    plot({out.name: history}, out / "learning_curve.png", title)
    print(f"curve: {(out / 'learning_curve.png').resolve()}")


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except KeyboardInterrupt as stop:  # the example's trainer has checkpointed the step it stopped at
        sys.exit(f"interrupted ({stop or 'before training'}); add resume=true to the same command to continue")
