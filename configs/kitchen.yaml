# python examples/kitchen.py [word=value ...] [section.key=value ...]
#   words: preset=paper|small|smoke  video=oracle|nearest[:<demo dir>]|trained|<checkpoint.pt>
#          seed=<int>  out_dir=<folder>  resume=true  eval_only=true  ablation=<name>  device=cpu|cuda
# Order: this file, then the preset, then the ablation, then the command line. Sections mirror the torchrl_vg components
# they feed (torchrl_vg.experiment.make_experiment, as configs/metaworld_door_open.yaml).
# The Franka kitchen (gymnasium-robotics' FrankaKitchen-v1, standing in for the paper's Calvin): the subtasks with a
# scripted expert (torchrl_vg.data.KITCHEN_EXPERT_PLANS), one multi-task policy, demos from that expert.

run:
  out_dir: runs/kitchen   # results, videos, checkpoints, logs
  seed: 0
  preset: auto            # paper where CUDA is available, small otherwise
  ablation: none
  resume: false           # continue the run in out_dir from its last checkpoint / only evaluate it (both start from
  eval_only: false        #   the run's config.json; words given then go on top)
  device: auto

env:                      # torchrl_vg.envs.make_kitchen_envs
  task: kitchen           # the scene (there is one)
  tasks: [slide cabinet, light switch]   # its subtasks (those with a scripted expert), one policy and one buffer
  image_size: 128
  camera: null            # null: the free camera that shows every object (torchrl_vg.envs.kitchen.KITCHEN_CAMERA)
  max_episode_steps: 120  # random exploration episodes

demos:                    # torchrl_vg.data.record_kitchen_demos (the scripted expert; frames only), per subtask
  source: kitchen
  n_episodes: 20
  max_episode_steps: 120

video:                    # the video model that plans subgoals (torchrl_vg.experiment.make_video_model)
  model: nearest          # nearest[:<demo dir>] (retrieval from the expert's demos: the kitchen starts from nearly one state,
                          #   so the nearest demo is nearly the oracle's plan) | oracle (the expert in a copy of the kitchen) |
                          #   trained (an AVDC-style model trained on the demos) | <a checkpoint>
  kind: video             # what `trained` trains: video (AVDCVideoModel) | susie (SubgoalImageModel: the paper's "Ours w/ SuSIE")
  subgoal_steps: [10, 14] # kind=susie: env steps from a frame to its subgoal
  closed_loop: false      # plan each new subgoal from the current observation (false: the paper's plan per reset)
  preset: avdc            # AVDCVideoModel preset when training one: avdc | small | small_p2
  model_size: null        # the video model's own image size (null: env.image_size)
  text_encoder: minilm    # the task texts' encoder: minilm (offline) | <a local folder of CLIP ViT-B/32's text model>
  residual: false
  prediction_type: v_prediction
  first_frame_prob: 0.0
  reference_plan: false
  minutes: 600            # training budget when training one
  batch_size: 8
  lr: 0.0001
  num_inference_steps: 10 # DDIM steps per plan
  precision: auto
  compile: auto
  cache_dir: runs/video_models   # trained video models and the demos (kitchen_demos_<size>px) are kept here
  edit: null
  consensus: 1            # K >= 3: the medoid of K sampled plans (ConsensusVideoModel); 1: the paper's one plan
  refine_every: 0
  refine_steps: 100
  refine_max_episodes: 50
  refine_min_episodes: 5
  refine_lr: 0.0003
  edit_demos: null

policy:                   # torchrl_vg.modules.ChunkedDiffusionActor: the paper's policy table (same as Meta-World's)
  kind: diffusion
  preset: paper
  horizon: 16             # h
  n_action_steps: 8       # executed per call
  num_inference_steps: 8  # DDIM steps
  timestep_spacing: leading # leading (diffusers' default, t=84) | trailing (from pure noise, t=99: Meta-World's presets; the kitchen's
                          #   oracle policy scored 8 % with it vs 24 % with leading, one policy: not switched here; docs/grounding.md)
  goal_size: null
  goal_augment: none
  goal_augment_p: 0.5

explore:                  # torchrl_vg.collectors.VideoGuidedCollector; counts are per task (the paper's Appendix table)
  n_random_init: 50       # n_r (Libero)
  n_random_extra: 2       # n_r' (Libero)
  random_every: 500       # q_r
  video_every: 200        # q_v: one video-guided episode per task
  chunk_len: 24           # l_c
  sigma: 0.003            # the release's per-step noise around a chunk's mean
  gripper_dims: [7, 8]    # the two finger joints: one -1 / +1 per chunk
  low: null               # the chunk means' bounds: null, the action spec's (9 joint velocities in [-1, 1])
  high: null
  steps_per_subgoal: [32, 48]   # 4-6 policy calls of 8 actions per plan frame (the release's)
  video_episode_steps: 336      # the whole 7-frame plan at 48 steps a frame
  grasp_primitive: false  # (LIBERO's; the kitchen's subtasks push, they grasp nothing)
  num_workers: auto
  ray: false
  ray_address: null
  ray_workers: 2

buffer:                   # torchrl_vg.data.HindsightReplayBuffer, shared by the subtasks
  capacity: 1200          # episodes per pool: the paper's multi-task replay buffer size
  random_fraction: 0.3    # batch share of the random pool (the release's 0.3)
  storage: memmap         # 1200 episodes of 128 px frames do not fit in memory: memory | memmap

train:                    # torchrl_vg.trainers.VideoGuidedTrainer
  warm_start_steps: 10000 # N_r
  iterations: 200000      # N (the paper's Libero: 200k, saturating earlier)
  batch_size: 64
  lr: 0.0001
  grad_clip: 1.0
  eval_every: 10000
  eval_after_warm_start: true  # the evaluation at iteration 0, right after the warm start (false: only every eval_every and at the end)
  ckpt_every: 5000
  log_every: 100
  minutes: null
  precision: auto
  compile: false          # torch.compile the policy's networks for the updates: false | true | auto (the paper preset)

eval:                     # torchrl_vg.evaluation.evaluate_tasks: every subtask
  n_episodes: 25          # per subtask
  steps_per_subgoal: 40
  max_episode_steps: 336
  n_videos: 2
  seed: 1000
  num_workers: auto
  lockstep: false

log:
  backends: [csv, wandb]
  wandb_mode: offline
  wandb_project: torchrl_vg

presets:
  paper:                  # the paper's hyperparameters (a GPU)
    train.compile: auto
  small:                  # CPU, 2 cores
    env.image_size: 64
    policy.preset: small
    video.preset: small_p2
    video.model_size: 32
    video.first_frame_prob: 0.5
    video.minutes: 60
    video.lr: 0.001
    video.residual: true
    video.prediction_type: sample
    explore.n_random_init: 20
    explore.n_random_extra: 1
    explore.random_every: 250
    explore.video_every: 100
    buffer.capacity: 300
    buffer.storage: memory
    train.warm_start_steps: 2000
    train.iterations: 30000
    train.minutes: 60
    train.eval_every: 2500
    train.ckpt_every: 2500
    eval.num_workers: 1
    explore.num_workers: 1
  smoke:                  # the test suite: one subtask, every phase once
    env.tasks: [slide cabinet]
    env.image_size: 16
    env.max_episode_steps: 8
    demos.n_episodes: 1
    policy.preset: small
    policy.horizon: 4
    policy.n_action_steps: 2
    explore.n_random_init: 1
    explore.n_random_extra: 1
    explore.random_every: 2
    explore.video_every: 2
    explore.chunk_len: 4
    explore.steps_per_subgoal: 3
    explore.video_episode_steps: 12
    buffer.capacity: 4
    buffer.storage: memory
    train.warm_start_steps: 2
    train.iterations: 2
    train.batch_size: 4
    train.eval_every: 2
    train.ckpt_every: 0
    train.log_every: 1
    eval.n_episodes: 1
    eval.n_videos: 0
    eval.steps_per_subgoal: 3
    eval.max_episode_steps: 8
    eval.num_workers: 1
    explore.num_workers: 1
    log.backends: [csv]

ablations:
  none: {}
  no_bootstrap:           # "w/o rand": no random exploration at all
    explore.n_random_init: 0
    explore.n_random_extra: 0
    train.warm_start_steps: 0
  no_extra_random:
    explore.n_random_extra: 0
  no_video:
    explore.video_every: 0
  single_action:
    policy.kind: mlp
