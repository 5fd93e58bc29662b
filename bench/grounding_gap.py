"""The grounding gap of a trained policy: its success with real plans minus its success with a video model's.

    python bench/grounding_gap.py RUN_DIR --video oracle runs/video_models/<model>/video_model.pt [nearest] [eval.seed=1000 ...]

For the last checkpoint of a run of ``examples/metaworld_door_open.py`` (or ``bench/learning.py``),
one evaluation per plan source (``--video``: any ``video=`` value of the example: ``oracle``,
``trained``, ``nearest[:<demo dir>]``, a checkpoint, ``avdc:<model-24.pt>``), all on the same layouts
(the run's eval section: 25 episodes, ``eval.seed=1000`` unless words say otherwise; the same policy
weights, the EMA). The *grounding gap* of a video model is the success with ``oracle`` plans minus
the success with its plans, so ``oracle`` is evaluated first whether named or not. When the run's own last
evaluation scored the same checkpoint on the same layouts (``results.json``), it is a row too (the run's own video
model, not evaluated again). The table also
gives the run's own video-guided exploration: the share of its exploration episodes that succeeded
(with the plans it trained with). Writes ``RUN_DIR/grounding_gap.json``; the evaluations' videos
are under ``RUN_DIR/eval_only/``. Extra ``section.key=value`` words go to every evaluation (e.g.
``eval.n_episodes=10``, ``video.num_inference_steps=3``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from _example import load_example  # bench/ is on sys.path when a bench runs as a script


def grounding_gap(run: Path, videos: list[str], words: list[str]) -> dict:
    """``{"run", "exploration", "rows": [{"video", "success_rate", "gap"}]}`` of one run's last checkpoint."""
    example = load_example()
    sources = ["oracle"] + [v for v in videos if v != "oracle"]
    rows, exploration = [], None
    for video in sources:
        summary = example.main([f"out_dir={run}", "eval_only=true", f"video={video}", *words])
        exploration = summary.get("exploration", exploration)
        rows.append({"video": video, "success_rate": summary["result"]["success_rate"], "iteration": summary["iteration"],
                     "n_episodes": summary["eval"]["n_episodes"], "eval_seed": summary["eval"]["seed"]})
    own = own_final_row(run, rows[0], words)
    if own is not None and own["video"] not in sources:
        rows.append(own)
    oracle = rows[0]["success_rate"]
    for row in rows:
        row["gap"] = oracle - row["success_rate"]
    return {"run": str(run), "words": words, "exploration": exploration, "rows": rows}


def own_final_row(run: Path, oracle_row: dict, words: list[str]) -> dict | None:
    """The run's own last evaluation (its ``results.json``, with the plans it trained with) as a row, when it scored the
    same checkpoint on the same layouts (the same iteration, ``eval.seed`` and episode count; no other words): the
    gap of the run's own video model without evaluating it again. ``None`` otherwise."""
    results, config = run / "results.json", run / "config.json"
    if words or not (results.is_file() and config.is_file()):
        return None
    final, cfg = json.loads(results.read_text()).get("final") or {}, json.loads(config.read_text())
    same = (final.get("iteration") == oracle_row["iteration"] and cfg["eval"]["seed"] == oracle_row["eval_seed"]
            and cfg["eval"]["n_episodes"] == oracle_row["n_episodes"])
    if not same:
        return None
    return {"video": f"{cfg['video']['model']} (the run's own final evaluation)", "success_rate": final["success_rate"],
            "iteration": final["iteration"], "n_episodes": cfg["eval"]["n_episodes"], "eval_seed": cfg["eval"]["seed"]}


def print_gap(result: dict) -> None:
    """The table of :func:`grounding_gap`'s result."""
    rows = result["rows"]
    print(f"run {result['run']} at iteration {rows[0]['iteration']}: {rows[0]['n_episodes']} episodes per row, eval.seed={rows[0]['eval_seed']}")
    width = max(len(r["video"]) for r in rows)
    print(f"{'plans from':>{width}} {'success %':>9} {'gap (points)':>12}")
    for r in rows:
        print(f"{r['video']:>{width}} {100 * r['success_rate']:>9.0f} {100 * r['gap']:>12.0f}")
    for task, stats in (result["exploration"] or {}).items():
        print(f"exploration of {task!r}: {stats['video_episodes']} video-guided episodes, {100 * stats['video_success_rate']:.0f} % succeeded; "
              f"{stats['random_episodes']} random ones, {100 * stats['random_success_rate']:.0f} %")


def main(argv: list[str]) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a run folder with checkpoints/ (examples/metaworld_door_open.py out_dir)")
    parser.add_argument("--video", nargs="+", required=True, help="plan sources (video= values); oracle is always evaluated first")
    words = [w for w in argv if "=" in w and not w.startswith("-")]  # section.key=value words, wherever they stand
    args = parser.parse_args([w for w in argv if w not in words])
    if not (args.run / "checkpoints").is_dir():
        parser.error(f"{args.run} has no checkpoints/ folder: give the out_dir of a run of examples/metaworld_door_open.py")
    result = grounding_gap(args.run, args.video, words)
    print_gap(result)
    (args.run / "grounding_gap.json").write_text(json.dumps(result, indent=2))
    print(f"written: {(args.run / 'grounding_gap.json').resolve()}")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
