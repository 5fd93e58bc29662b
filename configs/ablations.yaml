# python examples/ablations.py [word=value ...] [section.key=value ...]
#   words: preset=small|smoke  video=oracle|trained|<checkpoint.pt>  tasks=[door-open-v3,handle-press-v3]
#          variants=[full,wo_rand,...]  seeds=[0,1]  minutes=<policy budget per run>  out_dir=<folder>
# The paper's ablation table (Section 5) and sweeps in one command: every variant is the main example's run
# (configs/metaworld_door_open.yaml, through torchrl_vg.experiment) at the same preset, video model, seeds and
# budget, with the variant's words on top; finished runs are reused, stopped ones resumed (run_or_reuse).

run:
  out_dir: runs/ablations
  preset: small             # the main example's preset for every run
  ablation: none            # (unused here; keeps the config format of the main example)
  tasks: [door-open-v3, handle-press-v3]
  variants: [full, wo_rand, wo_video, wo_extra_rand, single_action, qv_50, qv_200, horizon_8, horizon_32]
  seeds: [0, 1]             # one run per seed; mean ± std over them
  minutes: 120              # the policy's wall-time budget per run (train.minutes); null: the preset's
  video: oracle             # the main example's video= (the goals of exploration and evaluation)
  words: []                 # more words for every run, e.g. [train.eval_every=1000]

variants:                   # name -> its label in the table and the main example's words (the ablations: its `ablations`)
  full: {label: "Ours (full)", words: []}
  wo_rand: {label: "w/o rand", words: [ablation=no_bootstrap]}
  wo_video: {label: "w/o video", words: [ablation=no_video]}
  wo_extra_rand: {label: "w/o extra rand", words: [ablation=no_extra_random]}
  single_action: {label: "single action", words: [ablation=single_action]}
  qv_50: {label: "q_v = 50", words: [explore.video_every=50]}          # the small preset's q_v is 100
  qv_200: {label: "q_v = 200", words: [explore.video_every=200]}
  horizon_8: {label: "horizon 8", words: [policy.horizon=8, policy.n_action_steps=4]}      # the preset's: 16 / 8
  horizon_32: {label: "horizon 32", words: [policy.horizon=32, policy.n_action_steps=16]}

presets:
  small: {}
  smoke:                    # the test suite: two variants, one task, the main example's smoke runs
    run.preset: smoke
    run.tasks: [handle-press-v3]
    run.variants: [full, wo_video]
    run.seeds: [0]
    run.minutes: null
    run.words: [explore.n_random_init=1, train.warm_start_steps=1, train.iterations=3, train.eval_every=3, eval.n_episodes=1, eval.n_videos=0]

ablations:
  none: {}
