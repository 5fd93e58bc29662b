# python examples/metaworld_door_open.py [section.key=value ...]
# Sections mirror the torchrl_vg helpers they feed.

run:
  out_dir: runs/metaworld_door_open   # results, videos and demos go here
  seed: 0

env:                      # torchrl_vg.envs.make_metaworld_env
  task: door-open-v3
  image_size: 128         # the paper's resolution
  camera: corner
  max_episode_steps: 120  # the paper's episode length

demos:                    # torchrl_vg.data.record_expert_episodes (action-free, for the video model)
  n_episodes: 20          # the paper uses 15-20 per task
  max_episode_steps: 200
