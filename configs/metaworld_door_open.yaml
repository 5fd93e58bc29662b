# python examples/metaworld_door_open.py [word=value ...] [section.key=value ...]
#   words: preset=paper|small|smoke  video=trained|oracle|<checkpoint.pt>|avdc:<model-24.pt>|nearest[:<demo dir>]|diffusers:<pipeline folder>
#          task=<meta-world task>  seed=<int>  out_dir=<folder>  resume=true  eval_only=true  ablation=<name>  device=cpu|cuda
# Order: this file, then the preset, then the ablation, then the command line.
# Sections mirror the torchrl_vg components they feed.

run:
  out_dir: runs/metaworld_door_open   # results, videos, checkpoints, logs
  seed: 0
  preset: auto            # paper where CUDA is available, small otherwise
  ablation: none          # see `ablations` below
  resume: false           # continue the run in out_dir from its last checkpoint (resume and eval_only start
  eval_only: false        #   from the run's config.json; words given then go on top) / only evaluate it, no training
  device: auto            # policy training device: cuda if available

env:                      # torchrl_vg.envs.make_metaworld_env
  task: door-open-v3
  image_size: 128         # the paper's resolution
  camera: corner
  max_episode_steps: 120  # the paper's episode length

demos:                    # torchrl_vg.data.record_expert_episodes (action-free, for the video model)
  n_episodes: 20          # the paper uses 15-20 per task
  max_episode_steps: 200

video:                    # the video model that plans subgoals
  model: trained          # trained (train one from the demos, cached) | oracle | path to our checkpoint | avdc:<path to AVDC's model-24.pt> | nearest[:<demo dir>] (retrieval from the demos, no training)
                          #   | diffusers:<folder of a diffusers image-to-video pipeline's save_pretrained> (DiffusersVideoModel)
  kind: video             # what `trained` trains: video (AVDCVideoModel: the whole plan at once) | susie (SubgoalImageModel, SuSIE-style:
                          #   one subgoal image subgoal_steps ahead at a time, each from the last; the paper's "Ours w/ SuSIE"); a
                          #   checkpoint of either kind is recognised as such
  subgoal_steps: [10, 14] # kind=susie: env steps from a frame to its subgoal, drawn per training pair (7 subgoals of ~12 steps reach
                          #   the end of a 64-86-step door-open demo; SuSIE: 11-14 on Bridge)
  closed_loop: false      # plan each new subgoal from the current observation when a subgoal's steps are spent (SuSIE's loop;
                          #   VideoSubgoalTransform replan_each_subgoal), for any video model; false: the paper's plan per reset
                          #   (the small preset's model, seed 4: one policy 32 % open loop, 0 % closed; seed 5: 0 / 0; docs/grounding.md)
  preset: avdc            # AVDCVideoModel preset when training one: avdc | small | small_p2
  model_size: null        # the video model's own image size (null: env.image_size); smaller trains faster, and its plans
                          #   are resized to the env's (ResizedVideoModel); a checkpoint of that size is wrapped the same way
  text_encoder: minilm    # the task texts' encoder: minilm (offline; a trained avdc preset then takes 384-d text) | <a local folder of
                          #   CLIP ViT-B/32's text model (save_pretrained)>: AVDC's, needed by avdc:<model-24.pt>
  residual: false         # diffuse differences from the start frame (AVDCVideoModel residual=)
  prediction_type: v_prediction   # what its network predicts: v_prediction (AVDC) | sample
  first_frame_prob: 0.0   # share of training clips that start at a demo's first frame (0: AVDC's uniform starts)
  reference_plan: false   # train one that also sees the nearest other demo's plan and predicts the differences from it (it then plans beside retrieval, as video.edit=1)
  minutes: 600            # training budget when training one
  batch_size: 8
  lr: 0.0001
  num_inference_steps: 10 # DDIM steps per plan
  precision: auto         # the UNet's forward: auto (bf16 where the CPU/GPU has it in hardware, fp16 on GPUs without) | bf16 | fp16 | fp32
  compile: auto           # torch.compile the UNet when training one: auto (when a C++ compiler is there) | true | false
  cache_dir: runs/video_models   # trained video models are kept here and reused by later runs
  edit: null              # a strength in (0, 1]: the diffusion model edits the nearest demo's plan (RetrievalEditVideoModel) instead of sampling from noise (null: off; 1 for reference_plan models)
  consensus: 1            # K >= 3: each plan is the medoid of K plans sampled at once (ConsensusVideoModel: the most typical
                          #   draw, no reward or critic); 1: one plan, the paper's
  refine_every: 0         # closing the loop (torchrl_vg.video.refine): every N video-guided episodes, fine-tune the video model on the
                          #   run's successful ones (the env's success flag), mixed with its demos; 0: off (the paper: frozen)
  refine_steps: 100       # gradient steps per fine-tuning round
  refine_max_episodes: 50 # successful episodes kept (oldest dropped first)
  refine_min_episodes: 5  # no round until this many are kept (one or two would fit the model to their layouts)
  refine_lr: 0.0003       # the fine-tuning's Adam learning rate (the planning weights: an EMA of decay 0.99)
  edit_demos: null        # the demos retrieved from for edit and video=nearest (null: the video model's own training demos when beside it, else <cache_dir>/<task>_demos_<image_size>px, recorded there once)

policy:                   # torchrl_vg.modules.ChunkedDiffusionActor (or GoalConditionedMLPActor)
  kind: diffusion         # diffusion | mlp (the single-action ablation)
  preset: paper           # paper (87M, ResNet18) | small (CPU)
  horizon: 16             # h: actions predicted per call
  n_action_steps: 8       # executed per call
  num_inference_steps: 8  # DDIM steps
  timestep_spacing: leading # leading (diffusers' default: DDIM-8 starts at t=84; what runs before the key did) |
                          #   trailing (starts at t=99, pure noise; every preset's here). Sampling only (docs/grounding.md)
  goal_size: null         # null (the paper) | S: the goal encoder sees the goal averaged down to S x S (blind to a plan's grain)
  goal_augment: none      # none (the paper) | shift, blur, noise joined by '+': training goals corrupted like generated plans
  goal_augment_p: 0.5     # share of training goals corrupted when goal_augment is set

explore:                  # torchrl_vg.collectors.VideoGuidedCollector
  n_random_init: 200      # n_r: random episodes per task before training
  n_random_extra: 10      # n_r': more every random_every iterations
  random_every: 500       # q_r
  video_every: 200        # q_v: one video-guided episode per task (0: never)
  chunk_len: 24           # l_c of the random-chunk policy
  sigma: 0.003
  gripper_dims: [3]       # action dims drawn as one discrete -1 / +1 per chunk (the paper: "the gripper action is
                          #   discretized to -1 and 1"); Meta-World's 4th dim is the gripper; []: continuous like the rest
  steps_per_subgoal: [32, 48]   # env steps per plan frame (4-6 policy calls of 8 actions)
  video_episode_steps: 336      # a video-guided episode follows the whole plan: 7 frames x 48 (the release
                                # has no fixed limit; max_episode_steps above is the random episodes')
  num_workers: auto       # worker processes for the random episodes, each rolling out whole episodes (EpisodeWorkers): auto (the cores
                          #   this process may use, at most the episodes asked for at once) | an int (1: in this process); the same seed
                          #   gives the same episodes (2 workers on 2 cores: 2.06x the frames/s, docs/results.md)
  ray: false               # collect on Ray actors (torchrl_vg.collectors.RayVideoGuidedCollector; pip install "torchrl_vg[ray]")
  ray_address: null       # null: a local Ray instance; "auto" or "ray://<head>:10001": join that cluster
  ray_workers: 2          # Ray collection workers (each one CPU)

buffer:                   # torchrl_vg.data.HindsightReplayBuffer
  capacity: 500           # episodes per pool (FIFO)
  random_fraction: 0.3    # batch share of the random pool
  storage: memory         # memory | memmap

train:                    # torchrl_vg.trainers.VideoGuidedTrainer
  warm_start_steps: 10000 # N_r: updates on random data only
  iterations: 200000      # N
  batch_size: 64
  lr: 0.0001
  grad_clip: 1.0
  eval_every: 10000       # iterations between evaluations
  eval_after_warm_start: true  # the evaluation at iteration 0, right after the warm start (false: only every eval_every and at the end)
  ckpt_every: 5000        # updates between checkpoints
  log_every: 100
  minutes: null           # wall-time budget (bootstrap included); null: all the iterations
  precision: auto         # the updates' forward: auto (bf16 where the CPU/GPU has it in hardware, fp16 + loss scaling on GPUs without) | bf16 | fp16 | fp32
  compile: false          # torch.compile the policy's networks for the updates (the EMA that acts stays eager): false | true | auto (CUDA,
                          #   or a CPU with a C++ compiler); the paper preset: auto. CPU: 0.95x the update after minutes of compiling

eval:                     # torchrl_vg.evaluation.evaluate
  n_episodes: 25
  steps_per_subgoal: 40   # the release's evaluation: 5 policy calls per plan frame
  max_episode_steps: 336  # the whole plan (7 x 40), then a replan from the last frame; stops at the first success
  n_videos: 3             # side-by-side videos (plan | rollout) per evaluation
  seed: 1000              # fixed layouts, disjoint from the training seeds
  num_workers: auto       # worker processes the 25 episodes are split over, kept for the run (EvaluationWorkers): auto (the cores this
                          #   process may use, at most n_episodes) | an int (1: in this process); the same seed gives the same episodes
                          #   and successes whatever the count
  lockstep: false         # true: the workers' envs step together (TorchRL ParallelEnv), the policy and the video model batched here (a GPU)

log:
  backends: [csv, wandb]  # TorchRL loggers; csv needs nothing, wandb runs offline by default
  wandb_mode: offline     # offline | online
  wandb_project: torchrl_vg

presets:
  paper:                  # the paper's hyperparameters (a GPU: ~1 day)
    train.compile: auto             # compiled updates where it can (not measured on a GPU yet)
    policy.timestep_spacing: trailing   # as small's (measured there only)
  small:                  # CPU, 2 cores: about 1 h for the video model + 2 h for the policy
    env.image_size: 64
    demos.n_episodes: 200           # the video model's figures were measured on 200 demos (~5 min to record)
    policy.preset: small
    policy.goal_size: 32            # with goal_augment below: door-open with the trained model's plans 12 % at iteration 2,000
    policy.goal_augment: shift+blur+noise   #   and exploration 22 % (8 of 36) vs 0 of 27 for the paper's goal pathway (docs/grounding.md)
    policy.timestep_spacing: trailing   # the same 2 final policies: oracle plans 48 % vs leading's 20 %, trained plans 46 vs 36 %
    video.preset: small_p2          # small on 2x2 pixel patches: x0 error at t = 99 0.016 vs 0.023 after a CPU hour
    video.model_size: 32            # trained and sampled at 32x32: ~5x the steps of 64x64 in an fp32 CPU hour (plans: docs/grounding.md)
    video.first_frame_prob: 0.5     # plans start at the reset frame: its t = 99 error 0.0127 vs 0.0161 after 2 CPU hours
    video.minutes: 60
    video.lr: 0.001                 # vs 3e-4: plan MSE on new layouts 0.0132 vs 0.0143 after a CPU hour
    video.residual: true            # a CPU hour: predicting the differences from the start frame, not v,
    video.prediction_type: sample   #   gives clean plans (loss 0.026 after 741 steps vs 2,316 with AVDC's v)
    explore.n_random_init: 100
    explore.n_random_extra: 5
    explore.random_every: 250
    explore.video_every: 100
    # exploration keeps the release's [32, 48] steps per frame and 336-step video episodes: with them
    # door-open reached 52 % at 108 min on one idle core (with [16, 24] x 168: 28 % at 106 min, under load)
    buffer.capacity: 300
    train.warm_start_steps: 3000
    train.iterations: 30000
    train.minutes: 120              # the policy's CPU budget (bootstrap included), as the learning figures were measured
    train.eval_every: 2500
    train.ckpt_every: 2500
    eval.num_workers: 1             # the figures were measured in-process (2 kept workers: 0.56x the time on idle cores, bench/parallel_eval.py)
    explore.num_workers: 1          # the same: random episodes in-process, as when the figures were measured
  smoke:                  # the test suite: everything once, in well under a minute
    env.image_size: 32
    env.max_episode_steps: 24
    demos.n_episodes: 2
    video.model: oracle
    video.preset: small
    video.minutes: 0.05
    video.compile: false            # a first torch.compile takes minutes on a fresh machine
    policy.preset: small
    policy.timestep_spacing: trailing
    explore.n_random_init: 2
    explore.n_random_extra: 1
    explore.random_every: 4
    explore.video_every: 3
    explore.chunk_len: 8
    explore.steps_per_subgoal: 6
    explore.video_episode_steps: 30
    eval.steps_per_subgoal: 6
    eval.max_episode_steps: 30
    buffer.capacity: 10
    train.warm_start_steps: 4
    train.iterations: 8
    train.batch_size: 8
    train.eval_every: 4
    train.ckpt_every: 6
    train.log_every: 2
    eval.n_episodes: 2
    eval.n_videos: 1
    eval.num_workers: 1             # worker processes take seconds to start
    explore.num_workers: 1
    log.backends: [csv]

ablations:                # the paper's ablations (Section 5)
  none: {}
  no_bootstrap:           # the paper's "w/o rand": no random exploration at all (none before training, no warm
    explore.n_random_init: 0   #   start, none every q_r); the first data are the untrained policy's video-guided rollouts
    explore.n_random_extra: 0
    train.warm_start_steps: 0
  no_extra_random:        # only the initial random episodes
    explore.n_random_extra: 0
  no_video:               # random exploration only; goals at test time still come from the video model
    explore.video_every: 0
  single_action:          # a single-action MLP policy instead of the chunked diffusion policy
    policy.kind: mlp
