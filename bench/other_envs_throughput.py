"""Throughput of the LIBERO, kitchen and object-navigation envs: a bare loop vs ours inside a TorchRL Collector.

Prints frames per second of
  (default) the kitchen's own ``render()`` (gymnasium-robotics defaults), for reference,
  (a) a bare loop: the raw env stepped with random actions and rendered (LIBERO and kitchen: our
      tuned MuJoCo renderer; navigation: MiniWorld's own observation render), resetting when an
      episode ends,
  (r) rendering alone: the frames per second of the render calls inside that loop (physics and
      resets not counted; navigation: an extra ``render_obs()`` after each step, timed on its own),
  (r0) LIBERO and kitchen: (r) with the exact meshes (``max_mesh_faces=None``), in the same rounds,
      and r/r0, the speed-up of drawing each mesh with at most ``--max-mesh-faces`` triangles,
  (b) ``make_libero_env`` / ``make_kitchen_env`` / ``make_objectnav_env`` in torchrl's ``Collector``
      with a RandomPolicy,
measured alternately (a, b, a, b, ...) in one run; and the ratio b/a.

    python bench/other_envs_throughput.py                 # pinned to one core, 128x128
    python bench/other_envs_throughput.py --cores 0 --sizes 64 128
    python bench/other_envs_throughput.py --envs libero kitchen --max-mesh-faces 4000
"""

from __future__ import annotations

import argparse
import statistics
import time

from _timing import pin_cores  # bench/ is on sys.path when a bench runs as a script

import torchrl_vg  # noqa: F401  (MUJOCO_GL before mujoco, triton before GL)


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


def kitchen_bare_fps(size: int, frames: int, max_faces: int | None) -> tuple[float, float]:
    from torchrl_vg.envs.kitchen import KITCHEN_CAMERA, make_kitchen_gym_env
    from torchrl_vg.envs.rendering import MujocoPixelRenderer

    env = make_kitchen_gym_env("microwave")
    env.reset(seed=0)
    raw = env.unwrapped
    renderer = MujocoPixelRenderer(raw.model, size, camera=KITCHEN_CAMERA, max_mesh_faces=max_faces)
    renderer.render_pixels(raw.data)
    start, rendering = time.perf_counter(), 0.0
    for _ in range(frames):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        tick = time.perf_counter()
        renderer.render_pixels(raw.data)
        rendering += time.perf_counter() - tick
        if terminated or truncated:
            env.reset()
            renderer.render_pixels(raw.data)
    fps = frames / (time.perf_counter() - start)
    renderer.close()
    env.close()
    return fps, frames / rendering


def libero_bare_fps(size: int, frames: int, max_faces: int | None) -> tuple[float, float]:
    import numpy as np

    from torchrl_vg.envs.libero import PAPER_TASKS, LiberoGymEnv

    env = LiberoGymEnv(PAPER_TASKS[0], image_size=size, max_episode_steps=120, max_mesh_faces=max_faces)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    env.render_pixels()
    start, rendering = time.perf_counter(), 0.0
    for k in range(frames):
        env.env.step(rng.uniform(-1, 1, 7))  # the robosuite task itself, no wrapper
        tick = time.perf_counter()
        env.render_pixels()
        rendering += time.perf_counter() - tick
        if (k + 1) % 120 == 0:  # episodes of 120 steps, as the collector's
            env.reset()
            env.render_pixels()
    fps = frames / (time.perf_counter() - start)
    env.close()
    return fps, frames / rendering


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


def collector_fps(make_env, frames: int, frames_per_batch: int = 100) -> float:
    from torchrl.collectors import Collector
    from torchrl.envs.utils import RandomPolicy

    env = make_env()
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=frames_per_batch, total_frames=frames + frames_per_batch,
                          auto_register_policy_transforms=False)
    it = iter(collector)
    next(it)  # warm-up batch
    start, collected = time.perf_counter(), 0
    for batch in it:
        collected += batch.numel()
    fps = collected / (time.perf_counter() - start)
    collector.shutdown()
    env.close()
    return fps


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
    import functools

    from torchrl_vg.envs.kitchen import make_kitchen_env
    from torchrl_vg.envs.libero import PAPER_TASKS, make_libero_env
    from torchrl_vg.envs.objectnav import make_objectnav_env

    faces = args.max_mesh_faces or None
    print(f"frames={args.frames} rounds={args.rounds} cores={used} max_mesh_faces={faces}")
    print(
        f"{'env':>10} {'size':>5} {'default fps':>12} {'(r0) exact render':>18} {'(r) render fps':>15} {'r/r0':>5} "
        f"{'(a) bare fps':>13} {'(b) collector fps':>18} {'b/a':>6}"
    )
    for name in args.envs:
        for size in args.sizes:
            if name == "libero":
                default = float("nan")
                bare_fn = functools.partial(libero_bare_fps, size, args.frames)
                make = functools.partial(
                    make_libero_env, PAPER_TASKS[0], image_size=size, max_episode_steps=120, seed=0, max_mesh_faces=faces
                )
            elif name == "kitchen":
                default = kitchen_default_fps(size, max(args.frames // 20, 10))
                bare_fn = functools.partial(kitchen_bare_fps, size, args.frames)
                make = functools.partial(make_kitchen_env, "microwave", image_size=size, seed=0, max_mesh_faces=faces)
            else:
                default = float("nan")
                bare_fn = lambda max_faces, size=size: objectnav_bare_fps(size, args.frames * 4)  # noqa: E731
                make = functools.partial(make_objectnav_env, "house", "duck", image_size=size, seed=0)
            bare, render, exact, coll = [], [], [], []
            for _ in range(args.rounds):
                a, r = bare_fn(faces)
                bare.append(a)
                render.append(r)
                if name != "objectnav" and faces is not None:
                    exact.append(bare_fn(None)[1])
                coll.append(collector_fps(make, args.frames * (4 if name == "objectnav" else 1)))
            a, r, b = statistics.median(bare), statistics.median(render), statistics.median(coll)
            r0 = statistics.median(exact) if exact else float("nan")
            print(
                f"{name:>10} {size:>5} {default:>12.1f} {r0:>18.1f} {r:>15.1f} {r / r0:>5.2f} "
                f"{a:>13.1f} {b:>18.1f} {b / a:>6.3f}"
            )


if __name__ == "__main__":
    main()
