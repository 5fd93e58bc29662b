# python examples/compare.py [word=value ...] [section.key=value ...]
#   words: env=metaworld|kitchen|libero|objectnav  preset=small|smoke  video=oracle|<checkpoint.pt>  tasks=[door-open-v3,handle-press-v3]
#          (kitchen: ["slide cabinet"]; libero: a paper task's name or text, ["put the red mug on the plate"])
#          (objectnav: scene/target names or texts, ["studio/red box"]; default the studio's three targets)
#          methods=[bc,gcbc,dp_bc,dp_gcbc,mt_bc,avdc,ours]  seeds=[0,1]  minutes=<budget per method and task>  out_dir=<folder>
#          (mt_bc: multi-task BC with task-text features, one run on all the tasks' demos; the paper's multi-task baseline)
# Ours runs as its example does (configs/metaworld_door_open.yaml, kitchen.yaml, libero_scene.yaml or objectnav.yaml, through
# torchrl_vg.experiment) with the same preset, video model, wall-time budget and the env, policy and eval keys below
# (or reuses finished runs: ours.results); the baselines train on expert demos with actions; avdc trains nothing
# (the avdc section; Meta-World only).

run:
  out_dir: runs/compare
  env: metaworld           # metaworld | kitchen | libero | objectnav (torchrl_vg.experiment.benchmarks; ours: examples/kitchen.py's,
                           #   examples/libero_scene.py's or examples/objectnav.py's config; objectnav: discrete actions, so bc,
                           #   gcbc, mt_bc and ours only (its default methods), and its own tasks, episode length, plan spacing and
                           #   policy preset: Benchmark.compare_words, after the preset, before the command line)
  preset: small
  ablation: none           # (unused here; keeps the config format of the main example)
  tasks: [door-open-v3, handle-press-v3]
  methods: [bc, gcbc, dp_bc, dp_gcbc, avdc, ours]
  seeds: [0]               # one training run per seed; mean ± std over them
  minutes: 20              # wall-time budget per method, task and seed
  video: oracle            # the goals at evaluation (and ours' exploration): oracle | path to a video model | path to a
                           #   SuSIE-style subgoal image model (rows SuSIE* = goal-conditioned BC on its subgoals, Ours w/ SuSIE)

env:
  image_size: 64
  camera: auto             # auto: the env family's own (Meta-World: corner; the kitchen: its free camera; LIBERO: agentview)
  max_episode_steps: 120   # ours' random exploration episodes (the baselines learn from demos); object navigation's oracle plans within it

demos:                     # the expert's demos with their actions (record_expert_episodes / _kitchen_ / _libero_demos): the baselines' data
  n_episodes: 20           # 15-20 per task in the paper
  max_episode_steps: 200

policy:
  preset: small            # small | paper (network sizes of every method)
  horizon: 16
  n_action_steps: 8
  timestep_spacing: trailing # the diffusion baselines' DDIM spacing, as ours (leading: diffusers' default; in settings.json,
                           #   so results of before the key, sampled with leading, are not reused)

train:                     # the baselines (ours: the main example's config at the same preset)
  steps: 1000000           # the budget in minutes (or a flat curve) ends training first
  batch_size: 64
  lr: 0.0001
  eval_every: 1000         # updates between the evaluations of a baseline's curve (its last one is the reported point; 0: one at the end)
  flat_window: 2           # stop once the last flat_window evaluations lie within flat_points points (0: train the whole budget)
  flat_points: 8
  flat_rise: 4             # ... and the evaluations of the last third of the updates average at most flat_rise points above
                           #   the middle third's (a slow climb, 0/4/8/12 %, is not flat; null: the first test only)
  flat_floor: 10           # ... and the last flat_window evaluations average at least flat_floor % (a curve that has not left 0
                           #   trains its whole budget; null or 0: no floor)
  min_steps: 3000          # ... and not before this many updates

eval:                      # the same as the main example's eval at this preset, so that every method is scored alike
  n_episodes: 25
  n_videos: 2
  seed: 1000
  steps_per_subgoal: 40
  max_episode_steps: 336

avdc:                      # AVDC's action baseline (torchrl_vg.baselines.AVDCPolicy): plans -> flow -> object motion -> hand
  flow: dis                # dis | farneback (OpenCV's classical estimators; no flow network's weights here)
  prior: 0.001             # pull of the rigid-motion fit towards no motion (its unobserved depth component)
  plan_timeout: 15         # steps of a stalled hand before planning again (AVDC's)
  max_replans: 5           # (AVDC's)

ours:
  results: {}              # task -> finished runs' results.json to reuse instead of training, one per seed (a list)
  words: []                # more words for the main example, e.g. [train.eval_every=1000]

presets:
  small: {}
  smoke:
    env.image_size: 32
    env.max_episode_steps: 24
    demos.n_episodes: 2
    run.tasks: [handle-press-v3]
    run.minutes: 0.05
    train.steps: 3
    train.batch_size: 8
    train.eval_every: 2
    train.min_steps: 0
    eval.n_episodes: 2
    eval.n_videos: 0
    eval.steps_per_subgoal: 6
    eval.max_episode_steps: 30
    ours.words: [preset=smoke]

ablations:
  none: {}
