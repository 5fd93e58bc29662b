"""Throughput of the LIBERO, kitchen and object-navigation envs: a bare loop vs ours inside a TorchRL Collector and
inside Algorithm 1's collector.

Prints frames per second of
  (default) the kitchen's own ``render()`` (gymnasium-robotics defaults), for reference,
  (a) a bare loop: the raw env stepped with random actions and rendered (LIBERO and kitchen: our
      tuned MuJoCo renderer; navigation: MiniWorld's own observation render), resetting when an
      episode ends,
  (r) rendering alone: the frames per second of the render calls inside that loop (physics and
      resets not counted; navigation: an extra ``render_obs()`` after each step, timed on its own),
  (r0) LIBERO and kitchen: (r) with the exact meshes (``max_mesh_faces=None``), in the same rounds,
      and r/r0, the speed-up of drawing each mesh with at most ``--max-mesh-faces`` triangles,
  (w) our env wrapper alone: ``make_libero_env`` / ``make_kitchen_env`` / ``make_objectnav_env``
      stepped by TorchRL's ``step_and_maybe_reset`` with a RandomPolicy (the issue's "env wrapper"),
  (b) the same env in torchrl's ``Collector`` with a RandomPolicy (adds the collector's batching),
  (c) the same env in Algorithm 1's :class:`~torchrl_vg.collectors.VideoGuidedCollector`: its random exploration
      (the bootstrap's whole episodes of random chunks, ``ChunkedRandomPolicy``; navigation:
      ``DiscreteChunkedRandomPolicy``), each episode written into the replay buffer (what a run's exploration costs;
      frames per second of the frames stored, which is fewer than the steps asked for where episodes end early),
measured alternately (a, w, b, c, a, w, b, c, ...) in one run, on one env build per env (LIBERO builds take
10-50 s, and a new build starts from other initial states); and the ratios w/a, b/a and c/a.

    python bench/other_envs_throughput.py                 # pinned to one core, 128x128
    python bench/other_envs_throughput.py --cores 0 --sizes 64 128
    python bench/other_envs_throughput.py --envs libero kitchen --max-mesh-faces 4000
"""

from __future__ import annotations

import argparse
import statistics
import time

from _timing import pin_cores  # bench/ is on sys.path when a bench runs as a script

import torchrl_vg

torchrl_vg.setup_headless()  # MUJOCO_GL (egl unless set) before anything imports mujoco; triton before GL


def kitchen_default_fps(size: int, frames: int) -> float:
    from torchrl_vg.envs.kitchen import make_kitchen_gym_env

    env = make_kitchen_gym_env("microwave")
    env.unwrapped.robot_env.mujoco_renderer.width = env.unwrapped.robot_env.mujoco_renderer.height = size
    env.reset(seed=0)
    env.render()
    start = time.perf_counter()
    for _ in range(frames):
        env.step(env.action_space.sample())
        env.render()
    fps = frames / (time.perf_counter() - start)
    env.close()
    return fps


def mujoco_bare_fps(env, frames: int, exact_render) -> tuple[float, float, float]:
    """(a), (r) and (r0) on the env that (b) runs: its raw gymnasium env under our wrappers, stepped
    with random actions and rendered by the same renderer our wrapper calls; ``exact_render`` (or
    None) also renders every frame with the exact meshes, timed apart and left out of (a)."""
    import numpy as np

    wrapper = env._env  # PixelTaskWrapper: .env is the raw env, ._render_pixels our renderer call
    raw, render = wrapper.env, wrapper._render_pixels
    space = raw.action_space
    rng = np.random.default_rng(0)
    raw.reset(seed=0)
    render()
    start, rendering, exact = time.perf_counter(), 0.0, 0.0
    for _ in range(frames):
        action = rng.uniform(space.low, space.high).astype(space.dtype)
        _, _, terminated, truncated, _ = raw.step(action)
        tick = time.perf_counter()
        render()
        rendering += time.perf_counter() - tick
        if exact_render is not None:
            tick = time.perf_counter()
            exact_render()
            exact += time.perf_counter() - tick
        if terminated or truncated:
            raw.reset()
            render()
    fps = frames / (time.perf_counter() - start - exact)
    return fps, frames / rendering, frames / exact if exact else float("nan")


def objectnav_bare_fps(size: int, frames: int) -> tuple[float, float]:
    from torchrl_vg.envs.objectnav import make_objectnav_gym_env

    env = make_objectnav_gym_env("house", "duck", image_size=size)
    env.reset(seed=0)
    world = env.unwrapped
    start, rendering = time.perf_counter(), 0.0
    for _ in range(frames):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
        tick = time.perf_counter()
        world.render_obs()  # the same render the step just did, timed alone
        rendering += time.perf_counter() - tick
    fps = frames / (time.perf_counter() - start - rendering)
    env.close()
    return fps, frames / rendering


def env_loop_fps(env, frames: int) -> float:
    """(w): ``env`` stepped by TorchRL's ``step_and_maybe_reset`` with a RandomPolicy."""
    from torchrl.envs.utils import RandomPolicy

    policy = RandomPolicy(env.action_spec)
    td = env.reset()
    start = time.perf_counter()
    for _ in range(frames):
        _, td = env.step_and_maybe_reset(policy(td))
    return frames / (time.perf_counter() - start)


def collector_fps(env, frames: int, frames_per_batch: int = 100) -> float:
    """(b): ``env`` in torchrl's ``Collector`` with a RandomPolicy (the env is kept open)."""
    from torchrl.collectors import Collector
    from torchrl.envs.utils import RandomPolicy

    # An endless collector stopped by hand: one that runs to total_frames shuts down and closes its env.
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=frames_per_batch, total_frames=-1,
                          auto_register_policy_transforms=False)
    it = iter(collector)
    next(it)  # warm-up batch
    start, collected = time.perf_counter(), 0
    while collected < frames:
        collected += next(it).numel()
    fps = collected / (time.perf_counter() - start)
    collector.shutdown(close_env=False)
    return fps


def video_guided_fps(env, frames: int, episode_steps: int, random_policy=None, random_policy_kwargs=None) -> float:
    """(c): ``env``'s random exploration in Algorithm 1's collector: :class:`VideoGuidedCollector`'s bootstrap episodes
    (``episode_steps`` steps of random chunks each, stored in a :class:`HindsightReplayBuffer`), after one warm-up episode.
    The collector is not shut down, since that would close ``env``, which the next rounds step."""
    from torchrl_vg.collectors import VideoGuidedCollector
    from torchrl_vg.data import HindsightReplayBuffer
    from torchrl_vg.video import VideoModel

    class StartFrame(VideoModel):  # plans of the start frame: the video-guided side is not measured here
        num_frames = 1

        def generate(self, pixels, tasks, *, num_frames=None, generator=None):
            return pixels.unsqueeze(1).clone()

    n = max(frames // episode_steps, 1)
    buffer = HindsightReplayBuffer({"random": n + 1, "video": 1}, horizon=16, random_fraction=0.3, max_episode_steps=episode_steps, seed=0)
    extra = {} if random_policy is None else {"random_policy": random_policy, "random_policy_kwargs": random_policy_kwargs or {}}
    collector = VideoGuidedCollector({env.task_text: lambda: env}, StartFrame(), None, buffer, episode_steps=episode_steps,
                                     n_random_init=1, seed=0, **extra)
    collector.bootstrap(progress=False)  # warm-up episode
    collector.n_random_init = n
    stats = collector.stats[env.task_text]["random"]
    frames_before, start = stats.frames, time.perf_counter()
    collector.bootstrap(progress=False)
    return (stats.frames - frames_before) / (time.perf_counter() - start)  # the frames stored (an episode may end early)


def exact_renderer(name: str, env, size: int):
    """A renderer with the exact meshes on the env's model, camera and hidden groups, and the env's
    data to render, for (r0)."""
    from torchrl_vg.envs.kitchen import KITCHEN_CAMERA
    from torchrl_vg.envs.rendering import MujocoPixelRenderer

    raw = env._env.env
    if name == "libero":
        renderer = MujocoPixelRenderer(raw.env.sim.model._model, size, camera="agentview", hidden_geom_groups=(0,),
                                       max_texture_size=1024)  # the env's textures (make_libero_env's default): r/r0 is the meshes' alone
        return renderer, raw._data
    return MujocoPixelRenderer(raw.unwrapped.model, size, camera=KITCHEN_CAMERA), raw.unwrapped.data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["libero", "kitchen", "objectnav"], choices=["libero", "kitchen", "objectnav"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--max-mesh-faces", type=int, default=2000, help="LIBERO and kitchen: triangles per mesh (0: exact meshes)")
    parser.add_argument("--cores", type=int, default=1, help="pin the process to this many cores (0: no pinning)")
    args = parser.parse_args()
    used = pin_cores(args.cores)
    from torchrl_vg.envs.kitchen import make_kitchen_env
    from torchrl_vg.envs.libero import PAPER_TASKS, make_libero_env
    from torchrl_vg.envs.objectnav import make_objectnav_env

    faces = args.max_mesh_faces or None
    print(f"frames={args.frames} rounds={args.rounds} cores={used} max_mesh_faces={faces}")
    print(
        f"{'env':>10} {'size':>5} {'default fps':>12} {'(r0) exact render':>18} {'(r) render fps':>15} {'r/r0':>5} "
        f"{'(a) bare fps':>13} {'(w) wrapper fps':>16} {'w/a':>6} {'(b) collector fps':>18} {'b/a':>6} {'(c) ours fps':>13} {'c/a':>6}"
    )
    for name in args.envs:
        for size in args.sizes:
            if name == "objectnav":
                from torchrl_vg.exploration import DiscreteChunkedRandomPolicy

                bare, render, loop, coll, ours = [], [], [], [], []
                for _ in range(args.rounds):  # cheap builds: a fresh env per round
                    a, r = objectnav_bare_fps(size, args.frames * 4)
                    bare.append(a)
                    render.append(r)
                    env = make_objectnav_env("house", "duck", image_size=size, seed=0)
                    loop.append(env_loop_fps(env, args.frames * 4))
                    coll.append(collector_fps(env, args.frames * 4))
                    ours.append(video_guided_fps(env, args.frames * 4, 50, DiscreteChunkedRandomPolicy, {"chunk_len": 1}))
                    env.close()
                a, r, w, b, c = (statistics.median(v) for v in (bare, render, loop, coll, ours))
                print(
                    f"{name:>10} {size:>5} {'nan':>12} {'nan':>18} {r:>15.1f} {'nan':>5} {a:>13.1f} {w:>16.1f} {w / a:>6.3f} "
                    f"{b:>18.1f} {b / a:>6.3f} {c:>13.1f} {c / a:>6.3f}"
                )
                continue
            if name == "libero":  # one build (10-50 s) serves every round of (a), (r), (r0), (w) and (b)
                default = float("nan")
                env = make_libero_env(PAPER_TASKS[0], image_size=size, max_episode_steps=120, seed=0, max_mesh_faces=faces)
            else:
                default = kitchen_default_fps(size, max(args.frames // 20, 10))
                env = make_kitchen_env("microwave", image_size=size, max_episode_steps=120, seed=0, max_mesh_faces=faces)
            exact_r, data = exact_renderer(name, env, size) if faces is not None else (None, None)
            exact_render = None if exact_r is None else lambda: exact_r.render_pixels(data)
            bare, render, exact, loop, coll, ours = [], [], [], [], [], []
            for _ in range(args.rounds):
                a, r, r0 = mujoco_bare_fps(env, args.frames, exact_render)
                bare.append(a)
                render.append(r)
                exact.append(r0)
                loop.append(env_loop_fps(env, args.frames))
                coll.append(collector_fps(env, args.frames))
                ours.append(video_guided_fps(env, args.frames, 120))
            if exact_r is not None:
                exact_r.close()
            env.close()
            a, r, w, b, c = (statistics.median(v) for v in (bare, render, loop, coll, ours))
            r0 = statistics.median(exact)
            print(
                f"{name:>10} {size:>5} {default:>12.1f} {r0:>18.1f} {r:>15.1f} {r / r0:>5.2f} "
                f"{a:>13.1f} {w:>16.1f} {w / a:>6.3f} {b:>18.1f} {b / a:>6.3f} {c:>13.1f} {c / a:>6.3f}"
            )


if __name__ == "__main__":
    main()
