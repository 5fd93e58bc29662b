# python examples/libero_scene.py [word=value ...] [section.key=value ...]
#   words: preset=paper|small|smoke  scene=scene5|scene6  video=trained|nearest[:<demo dir>]|oracle|<checkpoint.pt>
#          seed=<int>  out_dir=<folder>  resume=true  eval_only=true  ablation=<name>  device=cpu|cuda
# Order: this file, then the preset, then the ablation, then the command line. Sections mirror the torchrl_vg components
# they feed (torchrl_vg.experiment.make_experiment, as configs/metaworld_door_open.yaml).
# LIBERO (the paper's Section 5.1 and Appendix): 8 LIBERO-90 tasks in 2 living-room scenes, one multi-task policy per scene.

run:
  out_dir: runs/libero    # results, videos, checkpoints, logs
  seed: 0
  preset: auto            # paper where CUDA is available, small otherwise
  ablation: none
  resume: false           # continue the run in out_dir from its last checkpoint / only evaluate it (both start from
  eval_only: false        #   the run's config.json; words given then go on top)
  device: auto

env:                      # torchrl_vg.envs.make_libero_envs
  task: LIVING_ROOM_SCENE5  # the scene (scene5 | scene6, the word scene=): its four tasks share one policy and one buffer
  tasks: null             # null: the scene's four tasks; or a list of their indices / names (a subset)
  image_size: 128         # the paper's resolution
  camera: agentview       # LIBERO's front camera
  max_episode_steps: 120  # the paper's episode length (its random-bootstrapping table)

demos:                    # action-free demos (frames only), for the video model and retrieval
  source: auto            # auto: hdf5 when hdf5_dir is set, else expert | hdf5 (LIBERO's own demonstrations) |
                          #   expert (torchrl_vg.data.record_libero_demos: a scripted pick-and-place, from the task's initial states)
  hdf5_dir: null          # the folder of libero_90's <task>_demo.hdf5 files (LIBERO's dataset; nothing is downloaded here)
  n_episodes: 20          # per task: the paper trains its video model on 20 demos per task (160 in all)
  max_episode_steps: 200  # source=expert: its step limit (it takes 60-99 steps; from the tasks' 50 fixed initial states,
                          #   which the evaluation draws from too, as LIBERO's own protocol does)
  rerender: true          # render the demos again from their recorded states with the env's own renderer (the frames
                          #   the env shows); false: LIBERO's recorded frames (robosuite's renderer), resized
  image_key: agentview_rgb  # the recorded stream read when rerender is false

video:                    # the video model that plans subgoals (torchrl_vg.experiment.make_video_model)
  model: trained          # trained (an AVDC-style model trained on the scene's demos, cached) | nearest[:<demo dir>] (retrieval
                          #   from the demos: the nearest first frame's demo) | oracle (LiberoOracle: the scripted expert in a
                          #   copy of the task, from the episode's exact state) | <a checkpoint> (examples/train_video_model.py)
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
  cache_dir: runs/video_models   # trained video models and the demos (<scene>_demos_<size>px; the expert's: <scene>_expert_...) are kept here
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
  gripper_dims: [6]       # LIBERO's 7th dim is the gripper: one -1 / +1 per chunk
  low: [-1, -1, -1, -0.01, -0.01, -0.01, -1]   # a_low / a_high of the chunk means: xyz +-1, orientation +-0.01
  high: [1, 1, 1, 0.01, 0.01, 0.01, 1]         #   ("a smaller value in the orientation action space", the paper's table)
  steps_per_subgoal: [32, 48]   # 4-6 policy calls of 8 actions per plan frame (the release's)
  video_episode_steps: 336      # the whole 7-frame plan at 48 steps a frame
  grasp_primitive: true   # the release's grasp primitive in video-guided episodes (torchrl_vg.exploration.GraspPrimitive: the wrist
                          #   camera's depth says an object is under the gripper, within reach -> descend, close); no_grasp: off
  grasp_probe: release    # when it fires (torchrl_vg.exploration.grasp_primitive.PROBES): release (its band and heights as read:
                          #   fires over the object 0 / 32 here, its band sees the table beyond the fingers) | calibrated (on our
                          #   renders: fires 32 / 32, lifts it 28 / 32; bench/grasp_probe.py; the presets' choice)
  num_workers: auto
  ray: false
  ray_address: null
  ray_workers: 2

buffer:                   # torchrl_vg.data.HindsightReplayBuffer, shared by the scene's tasks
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

eval:                     # torchrl_vg.evaluation.evaluate_tasks: every task of the scene
  n_episodes: 25          # per task, from LIBERO's fixed initial states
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
  paper:                  # the paper's hyperparameters (a GPU; the paper: ~36 h for 200k steps)
    train.compile: auto
    explore.grasp_probe: calibrated
  small:                  # CPU, 2 cores; LIBERO steps+renders at ~20 frames/s on an idle core
    env.image_size: 64
    policy.preset: small
    video.preset: small_p2          # the Meta-World small preset's video recipe (docs/grounding.md)
    video.model_size: 32
    video.first_frame_prob: 0.5
    video.minutes: 60
    video.lr: 0.001
    video.residual: true
    video.prediction_type: sample
    explore.grasp_probe: calibrated
    explore.n_random_init: 20       # 4 tasks x 20 x 120 steps: ~8 min on an idle core
    explore.n_random_extra: 1
    explore.random_every: 250
    explore.video_every: 100
    buffer.capacity: 300
    buffer.storage: memory
    train.warm_start_steps: 2000
    train.iterations: 30000
    train.minutes: 120
    train.eval_every: 10000         # 100 evaluation episodes of up to 336 steps cost ~25 min on an idle core (15 s each):
    train.eval_after_warm_start: false  #   one at the end of the budget only, so the budget goes to exploration
    train.ckpt_every: 2500
    eval.num_workers: 1
    explore.num_workers: 1
  smoke:                  # the test suite: one task, every phase once (its tests give video=oracle)
    env.tasks: [0]
    env.image_size: 32
    env.max_episode_steps: 8
    demos.n_episodes: 1
    demos.rerender: false
    video.model: nearest
    explore.grasp_probe: calibrated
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

ablations:                # the paper's LIBERO ablations (its Table: exploration) and the grasp primitive's
  none: {}
  no_grasp:               # video-guided exploration without the grasp primitive (the issue: reported with and without)
    explore.grasp_primitive: false
  no_bootstrap:           # "w/o rand": no random exploration at all
    explore.n_random_init: 0
    explore.n_random_extra: 0
    train.warm_start_steps: 0
  no_extra_random:        # only the initial random episodes
    explore.n_random_extra: 0
  no_video:               # random exploration only; goals at test time still come from the video model
    explore.video_every: 0
  single_action:          # a single-action MLP policy instead of the chunked diffusion policy
    policy.kind: mlp
