"""Evaluation on worker processes: wall time of ``evaluate`` in this process vs on 2 workers (and more where the machine has them).

Each evaluation scores a small untrained chunked diffusion policy (so every episode runs to the step limit:
the same work at every worker count) on a real Meta-World env with the oracle's plans. For each worker count it times:

- ``kept``: episode workers kept across evaluations (what a run does: ``eval.num_workers``), the start-up excluded
  (timed alone in its own column);
- ``own``: episode workers started for the call and stopped after it (``evaluate(num_workers=N)``), start-up included;
- ``lockstep``: envs stepped together on TorchRL ``ParallelEnv`` workers with the policy here (``lockstep=True``).

The ways take turns in one run (then again in reverse order); each row gives its median time, that time over one
in-process evaluation's, and whether its successes and episode lengths are those of the in-process evaluation (episode
workers: always, the episodes are seeded whole; lockstep: the policy's noise depends on the batch).

    python bench/parallel_eval.py                              # 1 and 2 workers (more if this machine has the cores)
    python bench/parallel_eval.py --workers 1 2 4 8 --episodes 25 --max-steps 336 --image-size 128
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import torchrl_vg

torchrl_vg.setup_headless()  # MUJOCO_GL (egl unless set) before anything imports mujoco; triton before GL

import torch  # noqa: E402

from torchrl_vg.collectors import available_cores  # noqa: E402
from torchrl_vg.envs import make_metaworld_env  # noqa: E402
from torchrl_vg.evaluation import EvaluationWorkers, evaluate  # noqa: E402
from torchrl_vg.modules import ChunkedDiffusionActor  # noqa: E402
from torchrl_vg.video import OracleVideoModel  # noqa: E402
from _timing import worker_counts  # noqa: E402  (bench/ is on sys.path when a bench runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="door-open-v3")
    parser.add_argument("--workers", type=int, nargs="+", default=None, help="worker counts (default: 1, 2, 4, ... up to the cores)")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--max-steps", type=int, default=80)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=1, help="turns (each turn runs every way in both orders)")
    parser.add_argument("--preset", default="small", help="the policy's ChunkedDiffusionActor preset")
    args = parser.parse_args()
    cores = available_cores()
    counts = worker_counts(parser, args.workers, cores)
    make = functools.partial(make_metaworld_env, args.task, image_size=args.image_size, state="full", sim_state=True,
                             max_episode_steps=args.max_steps)
    probe = make()
    task_text, spec = probe.task_text, probe.action_spec
    probe.close()
    torch.manual_seed(0)
    actor = ChunkedDiffusionActor(spec, image_size=args.image_size, preset=args.preset).eval()
    policy, oracle = actor.as_multistep(), OracleVideoModel(image_size=args.image_size)

    kw = dict(task_text=task_text, n_episodes=args.episodes, max_steps=args.max_steps, steps_per_subgoal=40, seed=1000, n_videos=0, progress=False)
    kept, startup = {}, {}
    for w in (w for w in counts if w > 1):  # processes, imports, env builds: paid once per run
        tic = time.perf_counter()
        kept[w] = EvaluationWorkers({task_text: make}, oracle, policy, w)
        startup[w] = time.perf_counter() - tic
    ways = {"in process": lambda: evaluate(policy, make, oracle, **kw)}
    for w in kept:
        ways[f"kept {w}"] = functools.partial(lambda w: evaluate(policy, make, oracle, workers=kept[w], **kw), w)
        ways[f"own {w}"] = functools.partial(lambda w: evaluate(policy, make, oracle, num_workers=w, **kw), w)
        ways[f"lockstep {w}"] = functools.partial(lambda w: evaluate(policy, make, oracle, num_workers=w, lockstep=True, **kw), w)
    times: dict[str, list[float]] = {name: [] for name in ways}
    results: dict[str, dict] = {}
    order = list(ways)
    for turn in range(args.repeats):
        for name in order + order[::-1]:
            tic = time.perf_counter()
            results[name] = ways[name]()
            times[name].append(time.perf_counter() - tic)
    for workers in kept.values():
        workers.shutdown()
    base = statistics.median(times["in process"])
    print(f"{args.task}, {args.episodes} episodes x {args.max_steps} steps at {args.image_size}px, oracle plans, {args.preset} policy; "
          f"{cores} cores, torch threads {torch.get_num_threads()}, {2 * args.repeats} evaluations per way; "
          f"kept workers' start-up {', '.join(f'{w}: {t:.1f} s' for w, t in startup.items()) or 'none'}")
    print(f"{'way':>12} {'median s':>9} {'x in-process time':>18} {'same result as in process':>26}")
    for name in ways:
        t = statistics.median(times[name])
        same = results[name]["successes"] == results["in process"]["successes"] and results[name]["episode_steps"] == results["in process"]["episode_steps"]
        print(f"{name:>12} {t:>9.1f} {t / base:>18.2f} {str(same):>26}")

if __name__ == "__main__":
    main()
