"""The paper-style comparison table: success % (mean +- std over seeds) per method and task.

Methods trained with action labels carry an asterisk, as in the paper's tables.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

from torchrl_vg.evaluation.evaluate import mean_std

#: display names of the methods (the baselines with a * used action labels; AVDC and ours did not)
METHOD_NAMES = {"bc": "BC*", "gcbc": "GCBC*", "dp_bc": "DP BC*", "dp_gcbc": "DP GCBC*", "mt_bc": "Multi-task BC* (text)", "avdc": "AVDC",
                "ours": "Ours"}

#: the rows' names when the goals are a SuSIE-style subgoal image model's (the paper's LIBERO table: SuSIE* is
#: goal-conditioned BC on its subgoals, "Ours w/ SuSIE" our method on them); BC and DP BC see no goal and keep theirs
SUSIE_METHOD_NAMES = METHOD_NAMES | {"gcbc": "SuSIE* (GCBC)", "dp_gcbc": "SuSIE* (DP GCBC)", "ours": "Ours w/ SuSIE"}


def method_names(subgoal_images: bool = False) -> dict[str, str]:
    """The table's row names: :data:`METHOD_NAMES`, or :data:`SUSIE_METHOD_NAMES` when the goals come from a
    subgoal image model (:class:`~torchrl_vg.video.SubgoalImageModel`) instead of a video model.

    Examples:
        >>> method_names()["dp_gcbc"], method_names(subgoal_images=True)["dp_gcbc"], method_names(True)["ours"]
        ('DP GCBC*', 'SuSIE* (DP GCBC)', 'Ours w/ SuSIE')
    """
    return dict(SUSIE_METHOD_NAMES if subgoal_images else METHOD_NAMES)


def _cell(rates: Sequence[float]) -> str:
    mean, std = mean_std(rates)
    return f"{100 * mean:.1f} ± {100 * std:.1f}" if len(rates) > 1 else f"{100 * mean:.1f}"


def comparison_rows(results: Mapping[str, Mapping[str, Sequence[float]]], names: Mapping[str, str] = METHOD_NAMES) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the table from ``{method: {task: [success rate per seed]}}`` (rows named by ``names``).

    The ``overall`` column averages the tasks per seed, then takes mean +- std over the seeds; it is
    ``"-"`` for a method missing a task or with different seed counts per task.

    Examples:
        >>> header, rows = comparison_rows({"dp_bc": {"door-open": [0.5, 0.7], "handle-press": [0.9, 0.9]},
        ...                                 "ours": {"door-open": [0.6], "handle-press": [1.0]}})
        >>> header
        ['method', 'door-open', 'handle-press', 'overall']
        >>> rows
        [['DP BC*', '60.0 ± 10.0', '90.0 ± 0.0', '75.0 ± 5.0'], ['Ours', '60.0', '100.0', '80.0']]
    """
    tasks = list(dict.fromkeys(task for per_task in results.values() for task in per_task))
    rows = []
    for method, per_task in results.items():
        counts = {len(per_task[t]) for t in tasks if t in per_task}
        n_seeds = min(counts)
        # the overall column averages seed by seed: with different seed counts per task it is left out ("-")
        complete = len(counts) == 1 and all(t in per_task for t in tasks)
        overall = [sum(per_task[t][s] for t in tasks) / len(tasks) for s in range(n_seeds)] if complete else []
        row = [names.get(method, method)] + [_cell(per_task[t]) if t in per_task else "-" for t in tasks]
        rows.append(row + [_cell(overall) if overall else "-"])
    return ["method", *tasks, "overall"], rows


#: the caption of the paper-style comparison
CAPTION = ("Success rate (%) over the evaluation episodes; mean ± std over seeds where there are several. "
           "* = trained on expert demonstrations with action labels.")


def write_comparison_table(results: Mapping[str, Mapping[str, Sequence[float]]], out_dir: str | Path, *, note: str = "",
                           names: Mapping[str, str] = METHOD_NAMES, caption: str = CAPTION, stem: str = "comparison") -> dict[str, Path]:
    """Writes ``<stem>.md``, ``<stem>.csv`` and ``<stem>.png`` (a bar plot) to ``out_dir``: rows named by ``names``,
    the table's ``caption``, then ``note``.

    Examples:
        >>> import tempfile, pathlib
        >>> with tempfile.TemporaryDirectory() as d:
        ...     paths = write_comparison_table({"bc": {"door-open": [0.2]}, "ours": {"door-open": [0.6]}}, d)
        ...     print(pathlib.Path(paths["md"]).read_text().splitlines()[2])
        | BC* | 20.0 | 20.0 |
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    header, rows = comparison_rows(results, names)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", caption]
    if note:
        lines += ["", note]
    paths = {kind: out / f"{stem}.{kind}" for kind in ("md", "csv", "png")}
    paths["md"].write_text("\n".join(lines) + "\n")
    with open(paths["csv"], "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["method", "task", "seed_index", "success_rate"])
        for method, per_task in results.items():
            for task, rates in per_task.items():
                for i, rate in enumerate(rates):
                    writer.writerow([method, task, i, rate])
    _bar_plot(results, paths["png"], names)
    return paths


def _bar_plot(results: Mapping[str, Mapping[str, Sequence[float]]], path: Path, names: Mapping[str, str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(task for per_task in results.values() for task in per_task))
    width = 0.8 / max(len(results), 1)
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(tasks), 3.5))
    for i, (method, per_task) in enumerate(results.items()):
        stats = [mean_std(per_task[t]) if t in per_task else (0.0, 0.0) for t in tasks]
        xs = [k + (i - (len(results) - 1) / 2) * width for k in range(len(tasks))]
        ax.bar(xs, [100 * m for m, _ in stats], width, yerr=[100 * s for _, s in stats], label=names.get(method, method), capsize=2)
    ax.set_xticks(range(len(tasks)), tasks)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
