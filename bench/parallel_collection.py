"""Random collection on parallel env workers: frames/s of ``VideoGuidedCollector.bootstrap`` with 1 worker vs 2 (and more
where the machine has them), and whether the episodes are the same.

Each count collects the same random-chunk episodes (Algorithm 1's bootstrap, real Meta-World pixels, the real replay
buffer) and is timed whole, worker start-up included (what a run's bootstrap costs) and without it (the collection
alone, after the workers are up). Counts take turns in one run (1, 2, ..., then again in reverse order); the table gives
each count's median frames/s, its ratio to one worker's, and whether every episode's pixels and actions match one
worker's (an episode is seeded by its index alone, so they must).

    python bench/parallel_collection.py                          # 1 and 2 workers (more if this machine has the cores)
    python bench/parallel_collection.py --workers 1 2 4 --episodes 16 --image-size 128
    python bench/parallel_collection.py --ray                    # also whole episodes on Ray actors (a local instance)
    python bench/parallel_collection.py --video-tasks 2          # a 2-task run's video-guided episodes (oracle plans,
                                                                 #   a small untrained policy) instead of random ones

Two ways to use the cores, both with whole episodes per worker (each its own env and policy, one message per
episode): ``num_workers`` worker processes on this machine (``EpisodeWorkers``) and ``--ray``, Ray actors.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import torchrl_vg

torchrl_vg.setup_headless()  # MUJOCO_GL (egl unless set) before anything imports mujoco

import torch  # noqa: E402
from tensordict.nn import TensorDictModule  # noqa: E402

from torchrl_vg.collectors import VideoGuidedCollector, available_cores  # noqa: E402
from torchrl_vg.data import HindsightReplayBuffer  # noqa: E402
from torchrl_vg.envs import make_metaworld_env  # noqa: E402
from torchrl_vg.envs.metaworld import TASK_TEXTS, resolve_task  # noqa: E402
from torchrl_vg.video import OracleVideoModel  # noqa: E402
from _timing import worker_counts  # noqa: E402  (bench/ is on sys.path when a bench runs)


class RecordingBuffer(HindsightReplayBuffer):
    """The real replay buffer, which also keeps a checksum of each episode it stores (to compare worker counts)."""

    def extend(self, tensordict, *, source=None, task=None):
        self.checksums.append((int(tensordict["pixels"].long().sum()), float(tensordict["action"].double().sum())))
        return super().extend(tensordict, source=source, task=task)


def run(task: str, make, workers: int, episodes: int, steps: int, image_size: int, ray: bool = False) -> tuple[float, float, list]:
    """``(seconds with start-up, seconds of collection alone, checksums)`` of one bootstrap of ``episodes`` (``ray``: by
    ``workers`` Ray actors, each collecting whole episodes)."""
    buffer = RecordingBuffer({"random": episodes, "video": 1}, horizon=16, random_fraction=0.3, max_episode_steps=steps)
    buffer.checksums = []
    idle = TensorDictModule(torch.nn.Identity(), in_keys=["pixels"], out_keys=["unused"])  # no video episodes here
    tic = time.perf_counter()
    kwargs = {"episode_steps": steps, "n_random_init": episodes, "random_policy_kwargs": {"gripper_dims": (3,)}}
    envs, oracle = {TASK_TEXTS[resolve_task(task)]: make}, OracleVideoModel(image_size=image_size)
    if ray:
        from torchrl_vg.collectors.ray_collection import RayVideoGuidedCollector

        collector = RayVideoGuidedCollector(envs, oracle, idle, buffer, num_workers=workers, **kwargs)
    else:
        collector = VideoGuidedCollector(envs, oracle, idle, buffer, num_workers=workers, **kwargs)
    started = time.perf_counter()
    collector.bootstrap(progress=False)
    end = time.perf_counter()
    collector.shutdown()
    return end - tic, end - started, buffer.checksums


def run_video(tasks: list[str], workers: int, rounds: int, steps: int, image_size: int) -> tuple[float, float, list]:
    """The same triple for ``rounds`` rounds of video-guided episodes (one per task each, Algorithm 1's q_v step) of a
    multi-task collector: oracle plans, a small untrained chunked diffusion policy (its weights written for the workers
    at each round, as a run's are)."""
    from torchrl_vg.modules import ChunkedDiffusionActor

    makes = {TASK_TEXTS[resolve_task(t)]: functools.partial(make_metaworld_env, t, image_size=image_size, max_episode_steps=steps,
                                                             sim_state=True, state="full") for t in tasks}
    buffer = RecordingBuffer({"random": 1, "video": rounds * len(tasks)}, horizon=4, random_fraction=0.3, max_episode_steps=steps)
    buffer.checksums = []
    torch.manual_seed(0)
    probe = next(iter(makes.values()))()
    policy = ChunkedDiffusionActor(probe.action_spec, image_size=image_size, horizon=4, n_action_steps=2, preset="small").as_multistep()
    probe.close()
    tic = time.perf_counter()
    collector = VideoGuidedCollector(makes, OracleVideoModel(image_size=image_size), policy, buffer, num_workers=workers, episode_steps=steps,
                                     n_random_init=workers, steps_per_subgoal=10)
    started = time.perf_counter()
    collector.collect("video", rounds)
    end = time.perf_counter()
    collector.shutdown()
    return end - tic, end - started, buffer.checksums


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="door-open-v3")
    parser.add_argument("--workers", type=int, nargs="+", default=None, help="worker counts (default: 1, 2, 4, ... up to the cores)")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--steps", type=int, default=120, help="steps per random episode (the paper's 120)")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=1, help="turns per worker count (each turn runs the counts in both orders)")
    parser.add_argument("--ray", action="store_true", help="also the same counts of Ray actors (pip install 'torchrl_vg[ray]')")
    parser.add_argument("--video-tasks", type=int, default=0, help="time a multi-task run's video-guided episodes on this many tasks "
                        "(--episodes rounds of one per task) instead of random ones")
    args = parser.parse_args()
    if args.video_tasks and args.ray:
        parser.error("--video-tasks times episode workers only: drop --ray")
    video_tasks = ["door-open-v3", "drawer-open-v3", "handle-press-v3", "button-press-v3", "window-open-v3", "reach-v3"][: args.video_tasks]
    if args.video_tasks and len(video_tasks) < args.video_tasks:
        parser.error(f"--video-tasks={args.video_tasks}: at most 6")
    cores = available_cores()
    counts = worker_counts(parser, args.workers, cores)
    make = functools.partial(make_metaworld_env, args.task, image_size=args.image_size, max_episode_steps=args.steps, sim_state=True)  # the oracle's
    ways = [(w, False) for w in counts] + ([(w, True) for w in counts] if args.ray else [])
    if args.ray:
        import ray

        ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False)  # started once, outside the timings
    whole: dict[tuple, list[float]] = {way: [] for way in ways}
    alone: dict[tuple, list[float]] = {way: [] for way in ways}
    sums: dict[tuple, list] = {}
    for _ in range(args.repeats):
        for way in ways + ways[::-1]:
            if video_tasks:
                t_whole, t_alone, sums[way] = run_video(video_tasks, way[0], args.episodes, args.steps, args.image_size)
            else:
                t_whole, t_alone, sums[way] = run(args.task, make, *way[:1], args.episodes, args.steps, args.image_size, ray=way[1])
            whole[way].append(t_whole)
            alone[way].append(t_alone)
    frames = args.episodes * args.steps * max(1, len(video_tasks))
    first = ways[0]
    base_whole, base_alone = frames / statistics.median(whole[first]), frames / statistics.median(alone[first])
    what = (f"{args.episodes} rounds of video-guided episodes on {', '.join(video_tasks)}" if video_tasks else
            f"{args.task}: {args.episodes} random episodes")
    print(f"{what} x {args.steps} steps at {args.image_size}px; {cores} cores, torch threads {torch.get_num_threads()}, "
          f"{2 * args.repeats} collections per count")
    print(f"{'workers':>12} {'frames/s':>9} {'x 1 worker':>11} {'frames/s (no start-up)':>23} {'x 1 worker':>11} {'same episodes':>14}")
    for way in ways:
        fps_whole, fps_alone = frames / statistics.median(whole[way]), frames / statistics.median(alone[way])
        name = f"{way[0]} ray" if way[1] else f"{way[0]} proc"
        print(f"{name:>12} {fps_whole:>9.1f} {fps_whole / base_whole:>11.2f} {fps_alone:>23.1f} {fps_alone / base_alone:>11.2f} "
              f"{str(sums[way] == sums[first]):>14}")

if __name__ == "__main__":
    main()
