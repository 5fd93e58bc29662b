"""Resident memory of a LIBERO env, by texture cap and grasp probe, with the frames and the step time they give.

A LIBERO run holds a dozen envs (4 tasks x exploration, video-guided exploration with the grasp probe's second
renderer, evaluation), and every renderer's GL context keeps its own copy of the scene's textures (five of them
4096x4096). For each ``--caps`` value (``none``: the files' size) and each probe setting this prints

  (m1) the resident memory the first env adds (it also pays for the imports and the GL driver),
  (m)  the mean that each further env adds (``--envs`` envs in all, the scene's tasks in turn),
  (d)  the mean absolute difference of their reset frames to the uncapped ones, in grey levels (same tasks, same seeds),

each setting measured in a process of its own (so that freed memory of one does not serve the next), and

  (t)  the step time of an uncapped env and of each capped one, measured side by side in one process
       (alternating rounds of random steps), and their ratio.

    python bench/env_memory.py                          # scene 5, 64 px, caps none / 1024 / 512, with and without the probe
    python bench/env_memory.py --size 128 --caps none 1024 --envs 2
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from _timing import pin_cores  # bench/ is on sys.path when a bench runs as a script


def _rss_gb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**30


def _cap(text: str) -> int | None:
    return None if text == "none" else int(text)


def measure_memory(scene: str, size: int, cap: int | None, probe: bool, n_envs: int, frames_out: str) -> dict:
    """(m1), (m) and the reset frames of ``n_envs`` envs of ``scene``'s tasks, built one after the other in this process."""
    import numpy as np

    from torchrl_vg.envs import make_libero_env
    from torchrl_vg.envs.libero import scene_tasks

    tasks = scene_tasks(scene, None)
    envs, added, frames, last = [], [], [], _rss_gb()
    for i in range(n_envs):
        env = make_libero_env(tasks[i % len(tasks)], image_size=size, grasp_probe=probe, max_texture_size=cap, seed=i)
        frames.append(env.reset()["pixels"].numpy())
        envs.append(env)
        now = _rss_gb()
        added.append(now - last)
        last = now
    np.save(frames_out, np.stack(frames))
    for env in envs:
        env.close()
    return {"first": added[0], "each": sum(added[1:]) / max(len(added) - 1, 1)}


def step_times(scene: str, size: int, caps: list[int | None], steps: int, rounds: int) -> dict:
    """(t): ms per random step of one env per cap (the first task), in alternating rounds in this process."""
    from torchrl_vg.envs import make_libero_env
    from torchrl_vg.envs.libero import scene_tasks

    task = scene_tasks(scene, None)[0]
    envs = {cap: make_libero_env(task, image_size=size, max_texture_size=cap, seed=0) for cap in caps}
    totals = dict.fromkeys(caps, 0.0)
    for env in envs.values():
        env.rollout(steps, break_when_any_done=False)  # warm-up
    for _ in range(rounds):
        for cap, env in envs.items():
            tic = time.perf_counter()
            env.rollout(steps, break_when_any_done=False)
            totals[cap] += time.perf_counter() - tic
    for env in envs.values():
        env.close()
    return {cap: 1000 * total / (steps * rounds) for cap, total in totals.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="LIVING_ROOM_SCENE5")
    parser.add_argument("--size", type=int, default=64, help="frames' side in pixels")
    parser.add_argument("--caps", nargs="+", default=["none", "1024", "512"], help="max_texture_size values (none: the files' size)")
    parser.add_argument("--envs", type=int, default=3, help="envs built per setting (2 at least: the first pays for the imports)")
    parser.add_argument("--steps", type=int, default=25, help="random steps per timing round")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--cores", type=int, default=1, help="cores to pin to (0: no pinning)")
    parser.add_argument("--_one", help=argparse.SUPPRESS)  # internal: one memory setting, in a fresh process
    args = parser.parse_args(argv)
    if args.envs < 2:
        parser.error(f"--envs {args.envs}: give 2 at least (the first env also pays for the imports and the GL driver)")
    for cap in args.caps:
        if cap != "none" and not (cap.isdigit() and int(cap) >= 1):
            parser.error(f"--caps {cap}: give max_texture_size values as ints >= 1, or none")
    pin_cores(args.cores)
    import torchrl_vg

    torchrl_vg.setup_headless()
    if args._one:
        cap, probe, out = json.loads(args._one)
        print(json.dumps(measure_memory(args.scene, args.size, _cap(cap), probe, args.envs, out)))
        return

    import tempfile

    import numpy as np

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for probe in (False, True):
            for cap in args.caps:
                out = str(Path(tmp) / f"{cap}_{probe}.npy")
                words = [sys.executable, __file__, "--scene", args.scene, "--size", str(args.size), "--envs", str(args.envs),
                         "--cores", str(args.cores), "--_one", json.dumps([cap, probe, out])]
                done = subprocess.run(words, capture_output=True, text=True)
                if done.returncode != 0:
                    sys.exit(f"the measurement of max_texture_size={cap}, grasp probe {probe} failed:\n{done.stderr[-3000:]}")
                memory = json.loads(done.stdout.strip().splitlines()[-1])
                rows.append((probe, cap, memory, np.load(out).astype(np.float32)))
        reference = {probe: frames for probe, cap, _, frames in rows if cap == "none"}
        print(f"{args.scene}, {args.size} px, {args.envs} envs per setting (the scene's tasks in turn)")
        print("| grasp probe | max_texture_size | first env (m1) GB | each further env (m) GB | reset frames vs none (d) |")
        print("|---|---|---|---|---|")
        for probe, cap, memory, frames in rows:
            diff = f"{np.abs(frames - reference[probe]).mean():.2f}" if probe in reference else "n/a"
            print(f"| {'on' if probe else 'off'} | {cap} | {memory['first']:.2f} | {memory['each']:.2f} | {diff} |")
    caps = [_cap(c) for c in args.caps]
    times = step_times(args.scene, args.size, caps, args.steps, args.rounds)
    base = times.get(None)
    print("step time (t), side by side in one process:",
          ", ".join(f"{c or 'none'}: {ms:.0f} ms" + (f" ({ms / base:.2f}x none)" if base and c is not None else "") for c, ms in times.items()))


if __name__ == "__main__":
    main()
