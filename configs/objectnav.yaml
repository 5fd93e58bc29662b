# python examples/objectnav.py [word=value ...] [section.key=value ...]
#   words: preset=paper|small|smoke  video=oracle|nearest|trained|<checkpoint.pt>  scene=studio|apartment|office|house  seed=<int>  out_dir=<folder>  device=cpu|cuda
#          resume=true  eval_only=true
# Order: this file, then the preset, then the command line. Sections mirror the torchrl_vg components they feed.
# Object navigation (MiniWorld, standing in for the paper's iTHOR): one scene's three targets, one multi-task policy.

run:
  out_dir: runs/objectnav # results, videos, checkpoints, logs
  seed: 0
  preset: small
  device: cpu             # policy training device: cpu | cuda
  resume: false           # continue the run in out_dir from its last checkpoint (its config.json, then the words given)
  eval_only: false        # only evaluate the run's last checkpoint (into <out_dir>/eval_only), no training

env:                      # torchrl_vg.envs.make_objectnav_envs
  scene: studio           # studio | apartment | office | house (3 targets each)
  image_size: 128         # the paper's (its iTHOR video model: 128x128)
  max_episode_steps: 50   # the paper's iTHOR episode length
  done_ends_episode: false  # false: a done away from the target is a wasted step (the paper's env checks success after every
                          #   action; AI2-THOR's Done is a no-op) | true: it ends the episode, failed (the ObjectNav challenge's STOP)

demos:                    # torchrl_vg.envs.record_objectnav_demos (the scripted expert; frames only), per target
  source: objectnav
  n_episodes: 20          # the paper's (following AVDC): 20 demonstration image sequences per task
  max_episode_steps: 50

video:                    # the video model that plans subgoals (torchrl_vg.experiment.make_video_model)
  model: oracle           # oracle (ObjectNavOracle: the scripted expert in a copy of the scene) | nearest[:<demo dir>] (retrieval
                          #   from the expert's demos) | trained (an AVDC-style model trained on the demos' frames, cached) | <a checkpoint>
  num_frames: 7           # the oracle's plan frames (a trained model's: its own, 7)
  kind: video             # what `trained` trains: video (AVDCVideoModel) | susie (SubgoalImageModel)
  subgoal_steps: [2, 4]   # kind=susie: env steps from a frame to its subgoal
  closed_loop: false      # plan each new subgoal from the current observation (false: the paper's plan per reset)
  preset: avdc            # AVDCVideoModel preset when training one: avdc | small | small_p2
  model_size: null        # the video model's own image size (null: env.image_size; the paper's iTHOR model: 128)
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
  cache_dir: runs/video_models   # trained video models and the demos (objectnav_<scene>_demos_<size>px) are kept here
  edit: null
  consensus: 1            # K >= 3: the medoid of K sampled plans (ConsensusVideoModel); 1: the paper's one plan
  edit_demos: null

policy:                   # torchrl_vg.experiment.make_policy (GoalConditionedMLPActor, one action per call)
  kind: mlp
  preset: nav             # nav (the paper: ResNet18 + MLP [(1024, 256), (256, 128), (128, 4)]) | nav_small (the CPU encoder)
  horizon: 1              # h: the hindsight goal is the frame h steps on. 1: the paper's (its iTHOR policy's output horizon), and
                          #   the only h whose slices hold the done that ends a successful episode (the goal is the frame after
                          #   it, done leaves the view as it is). Studio, oracle, 20k iterations: h=3 29 %, h=1 51 % (seed 0; docs/results.md)

explore:                  # torchrl_vg.collectors.VideoGuidedCollector with DiscreteChunkedRandomPolicy; counts are per target
  n_random_init: 34       # n_r: the paper's 100 per scene, over its 3 targets
  n_random_extra: 1       # n_r': the paper's 2 per scene, rounded up to one per target
  random_every: 500       # q_r
  video_every: 50         # q_v: one video-guided episode per target
  chunk_len: 1            # l_c (the paper's iTHOR: 1)
  probs: null             # action weights (move ahead, turn left, turn right, done); null: uniform, the paper's
  steps_per_subgoal: 3    # env steps per plan frame

buffer:                   # torchrl_vg.data.HindsightReplayBuffer
  capacity: 1200          # episodes per pool (the paper's buffer size, shared by the tasks)
  random_fraction: 0.3    # batch share of the random pool

train:                    # torchrl_vg.trainers.VideoGuidedTrainer
  warm_start_steps: 10000 # N_r
  iterations: 100000      # the paper's iTHOR iterations
  batch_size: 64
  lr: 0.0001
  eval_every: 10000       # iterations between evaluations
  ckpt_every: 5000
  log_every: 100
  minutes: null           # wall-time budget (bootstrap included); null: all the iterations

eval:                     # torchrl_vg.evaluation.evaluate_tasks (every target)
  n_episodes: 25          # per target
  steps_per_subgoal: 3
  max_episode_steps: 50
  n_videos: 2
  seed: 1000              # layouts disjoint from the training seeds

log:
  backends: [csv, wandb]  # TorchRL's CSV logger (no setup) and wandb (offline unless wandb_mode=online), into <out_dir>/logs
  wandb_mode: offline
  wandb_project: torchrl_vg

presets:
  paper: {}               # the paper's sizes (a GPU)
  small:                  # CPU, 2 cores
    env.image_size: 64
    policy.preset: nav_small
    video.preset: small_p2          # the Meta-World small preset's video recipe (docs/grounding.md), at the env's 64 px
    video.first_frame_prob: 0.5
    video.minutes: 60
    video.lr: 0.001
    video.residual: true
    video.prediction_type: sample
    explore.n_random_init: 34
    buffer.capacity: 600
    train.warm_start_steps: 2000
    train.iterations: 20000
    train.minutes: 60
    train.eval_every: 2500
    train.ckpt_every: 2500
  smoke:                  # the test suite: every phase once, in seconds
    env.image_size: 32
    env.max_episode_steps: 10
    video.model: oracle
    policy.preset: nav_small
    explore.n_random_init: 2
    explore.random_every: 2
    explore.video_every: 1
    explore.steps_per_subgoal: 2
    buffer.capacity: 10
    train.warm_start_steps: 2
    train.iterations: 2
    train.batch_size: 8
    train.eval_every: 2
    train.ckpt_every: 0
    train.log_every: 1
    eval.n_episodes: 1
    eval.n_videos: 0
    eval.steps_per_subgoal: 2
    eval.max_episode_steps: 10
    log.backends: [csv]
    demos.n_episodes: 1
    demos.max_episode_steps: 10

ablations:                # none yet (load_experiment_config needs the section)
  none: {}
