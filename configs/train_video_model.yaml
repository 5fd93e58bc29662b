# python examples/train_video_model.py [section.key=value ...]

run:
  out_dir: runs/video_model_door_open
  seed: 0
  device: auto              # cuda when there is one, else cpu (or name one: cpu | cuda | cuda:1)

demos:                      # torchrl_vg.data.record_expert_episodes (frames only)
  task: door-open-v3
  n_episodes: 20
  image_size: 64
  camera: corner
  dir: null                 # a folder of saved demos to use instead of recording

model:                      # torchrl_vg.video.AVDCVideoModel
  preset: small_p2          # small | small_p2 (small on 2x2 pixel patches, twice as wide: faster per step and lower error) | avdc
  num_frames: 7
  num_inference_steps: 10
  # the small preset on a CPU: predict the differences from the start frame, not v (AVDC's: residual
  # false, v_prediction), which gives clean plans within the hour (see AVDCVideoModel's residual=)
  residual: true            # diffuse differences from the start frame instead of the frames
  prediction_type: sample   # what the network predicts: v_prediction (AVDC's) | sample (the frames / differences)
  text_encoder: minilm      # minilm (offline, 384-d; the avdc preset then takes 384-d text) | <a local folder of CLIP ViT-B/32's text model>
  reference_plan: false     # also condition on the nearest other demo's plan and predict the differences from it (plan with RetrievalEditVideoModel)
  precision: auto           # the UNet's forward: auto (bf16 where the CPU/GPU has it in hardware: ~2x on AMX CPUs; fp16 on GPUs without) | bf16 | fp16 | fp32

train:                      # torchrl_vg.video.training.train_video_model
  steps: 100000
  minutes: 60               # time budget; training stops at whichever comes first
  batch_size: 8
  lr: 0.001                 # AVDC: 1e-4 over 60k steps; a CPU hour (~5k steps): x0 error at t = 99 0.0108 vs 0.0134 with 3e-4
  sample_every: 250
  ckpt_every: 500
  first_frame_prob: 0.5     # share of clips that start at a demo's first frame (plans start there); 0: uniform starts (AVDC's)
  compile: auto             # torch.compile the UNet: auto (when a C++ compiler is there) | true | false; ~3 min once, then ~1.4x
  resume: false             # continue from run.out_dir/video_model.pt when it is there (steps: the total)
