"""Video-guided exploration on Meta-World door-open, end to end.

    python examples/metaworld_door_open.py [section.key=value ...]   # e.g. env.image_size=64

What runs today, top to bottom (each step a torchrl_vg component):
  1. the pixel env (make_metaworld_env) and a random rollout through TorchRL, written as a video;
  2. action-free expert demonstrations (record_expert_episodes), saved for the video model, with a
     video and a frame grid of one of them.
The video model, the exploration collector and the policy training of Algorithm 1 are the next
components to land (see CONTRIBUTING.md); this script grows with them.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import torchrl_vg  # noqa: F401  (headless rendering before mujoco loads)
from torchrl.envs.utils import RandomPolicy

from torchrl_vg.config import load_config
from torchrl_vg.data import record_expert_episodes
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.media import save_image_grid, write_video

log = logging.getLogger("metaworld_door_open")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "metaworld_door_open.yaml"


def main(argv: list[str]) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_config(CONFIG, argv)
    out = Path(cfg["run"]["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    env_cfg, seed = cfg["env"], cfg["run"]["seed"]

    # 1. The environment: uint8 "pixels", "success", the task text for the video model.
    env = make_metaworld_env(**env_cfg, seed=seed)
    log.info("env %s (%r): pixels %s", env.task_name, env.task_text, tuple(env.observation_spec["pixels"].shape))
    start = time.perf_counter()
    rollout = env.rollout(env_cfg["max_episode_steps"], RandomPolicy(env.action_spec))
    log.info("random rollout: %d steps at %.0f fps", rollout.shape[0], rollout.shape[0] / (time.perf_counter() - start))
    write_video(rollout["next", "pixels"], out / "random_rollout.mp4")
    env.close()

    # 2. Action-free demonstrations: the only supervision the video model gets.
    n = cfg["demos"]["n_episodes"]
    log.info("recording %d expert episodes (about %.0f s on 2 cores)", n, 1.5 * n)
    demos = record_expert_episodes(
        env_cfg["task"],
        n,
        image_size=env_cfg["image_size"],
        camera=env_cfg["camera"],
        seed=seed,
        max_episode_steps=cfg["demos"]["max_episode_steps"],
        out_dir=out / "demos",
    )
    log.info("kept %d successful episodes, dropped %d failures", len(demos), demos.n_failed)
    if len(demos):
        first = demos[0].frames
        write_video(first, out / "expert_demo.mp4")
        picks = first[[round(i * (len(first) - 1) / 7) for i in range(8)]]
        save_image_grid([picks], out / "expert_demo_frames.png")

    log.warning("video model training and video-guided exploration are not implemented yet")
    log.info("results: %s (random_rollout.mp4, expert_demo.mp4, expert_demo_frames.png, demos/)", out.resolve())


if __name__ == "__main__":
    main(sys.argv[1:])
