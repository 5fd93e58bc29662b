"""Env throughput: a bare gymnasium step+render loop vs make_metaworld_env inside a TorchRL Collector.

Prints frames per second of
  (default) Meta-World's own rgb_array rendering (default MuJoCo settings), for reference,
  (a) a bare loop: the raw Meta-World env stepped with random actions and rendered by our tuned
      renderer, and
  (b) make_metaworld_env inside torchrl's Collector with a RandomPolicy,
  (c) VideoGuidedCollector's random exploration (ChunkedRandomPolicy, whole episodes written to the
      HindsightReplayBuffer, a seeded reset per episode),
at each image size, measured alternately (a, b, c, a, b, c, ...) in one run; and the ratios b/a, c/a.

    python bench/env_throughput.py                  # pinned to one core, 64 and 128
    python bench/env_throughput.py --cores 2 --frames 2000
"""

from __future__ import annotations

import argparse
import statistics
import time

from _timing import pin_cores  # bench/ is on sys.path when a bench runs as a script

import torchrl_vg

torchrl_vg.setup_headless()  # MUJOCO_GL (egl unless set) before anything imports mujoco; triton before GL


def bare_loop_fps(task: str, size: int, frames: int) -> float:
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE

    from torchrl_vg.envs.rendering import MujocoPixelRenderer

    env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{task}-goal-observable"](seed=0)
    env._freeze_rand_vec, env.seeded_rand_vec, env.max_path_length = False, True, 120
    renderer = MujocoPixelRenderer(env.model, size, camera="corner", rotate180=True)
    env.reset()
    renderer.render_pixels(env.data)
    start = time.perf_counter()
    for _ in range(frames):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        renderer.render_pixels(env.data)
        if terminated or truncated:
            env.reset()
            renderer.render_pixels(env.data)
    fps = frames / (time.perf_counter() - start)
    renderer.close()
    env.close()
    return fps


def default_render_fps(task: str, size: int, frames: int) -> float:
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE

    env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{task}-goal-observable"](seed=0, render_mode="rgb_array")
    env.mujoco_renderer.width = env.mujoco_renderer.height = size
    env.mujoco_renderer.camera_name, env.mujoco_renderer.camera_id = "corner", None
    env.reset()
    env.render()
    start = time.perf_counter()
    for _ in range(frames):
        env.step(env.action_space.sample())
        env.render()
    fps = frames / (time.perf_counter() - start)
    env.mujoco_renderer._viewers["rgb_array"].free()  # free its GL context now (see rendering.py)
    env.close()
    return fps


def collector_fps(task: str, size: int, frames: int, frames_per_batch: int = 120) -> float:
    from torchrl.collectors import Collector
    from torchrl.envs.utils import RandomPolicy

    from torchrl_vg.envs import make_metaworld_env

    env = make_metaworld_env(task, image_size=size, seed=0)
    collector = Collector(
        env,
        RandomPolicy(env.action_spec),
        frames_per_batch=frames_per_batch,
        total_frames=frames + frames_per_batch,
        auto_register_policy_transforms=False,
    )
    it = iter(collector)
    next(it)  # warm-up batch
    start = time.perf_counter()
    collected = 0
    for batch in it:
        collected += batch.numel()
    fps = collected / (time.perf_counter() - start)
    collector.shutdown()
    env.close()
    return fps


def video_guided_random_fps(task: str, size: int, frames: int, episode_steps: int = 120) -> float:
    from torchrl_vg.collectors import VideoGuidedCollector
    from torchrl_vg.data import HindsightReplayBuffer
    from torchrl_vg.envs import make_metaworld_env
    from torchrl_vg.video import VideoModel

    class StartFrame(VideoModel):  # the video-guided side is not measured here
        num_frames = 1

        def generate(self, pixels, tasks, *, num_frames=None, generator=None):
            return pixels.unsqueeze(1).clone()

    n = max(frames // episode_steps, 1)
    buffer = HindsightReplayBuffer({"random": n + 1, "video": 1}, horizon=16, random_fraction=0.3, max_episode_steps=episode_steps, seed=0)
    make = {task: lambda: make_metaworld_env(task, image_size=size, max_episode_steps=episode_steps)}
    collector = VideoGuidedCollector(make, StartFrame(), None, buffer, episode_steps=episode_steps, n_random_init=1, seed=0)
    collector.bootstrap(progress=False)  # warm-up episode
    collector.n_random_init = n
    start = time.perf_counter()
    collector.bootstrap(progress=False)
    fps = n * episode_steps / (time.perf_counter() - start)
    collector.shutdown()
    return fps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="door-open-v3")
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--frames", type=int, default=1200)
    parser.add_argument("--rounds", type=int, default=3, help="alternating a/b rounds; medians are printed")
    parser.add_argument("--cores", type=int, default=1, help="pin the process to this many cores (0: no pinning)")
    args = parser.parse_args()
    used = pin_cores(args.cores)
    print(f"task={args.task} frames={args.frames} rounds={args.rounds} cores={used}")
    print(f"{'size':>5} {'default fps':>12} {'(a) bare fps':>13} {'(b) collector fps':>18} {'(c) video-guided random fps':>28} {'b/a':>6} {'c/a':>6} {'a/default':>10}")
    for size in args.sizes:
        default = default_render_fps(args.task, size, max(args.frames // 10, 50))
        bare, coll, guided = [], [], []
        for _ in range(args.rounds):
            bare.append(bare_loop_fps(args.task, size, args.frames))
            coll.append(collector_fps(args.task, size, args.frames))
            guided.append(video_guided_random_fps(args.task, size, args.frames))
        a, b, c = statistics.median(bare), statistics.median(coll), statistics.median(guided)
        print(f"{size:>5} {default:>12.1f} {a:>13.1f} {b:>18.1f} {c:>28.1f} {b / a:>6.3f} {c / a:>6.3f} {a / default:>10.1f}")


if __name__ == "__main__":
    main()
