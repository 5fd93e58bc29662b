# python examples/finetune_video_pipeline.py run.pipeline=<folder> [section.key=value ...]
# Fine-tunes a local diffusers image-to-video pipeline (StableVideoDiffusionPipeline or LTXImageToVideoPipeline) on
# action-free demo frames and saves it with save_pretrained; the main example then plans with video=diffusers:<run.out_dir>.

run:
  pipeline: null            # a local folder a pipeline's save_pretrained wrote (nothing is downloaded)
  out_dir: runs/video_pipeline_door_open   # the fine-tuned pipeline (save_pretrained) and finetune.json
  seed: 0
  device: auto              # cuda when there is one, else cpu (or name one: cpu | cuda | cuda:1)

demos:                      # torchrl_vg.data.record_expert_episodes (frames only)
  task: door-open-v3
  n_episodes: 20
  image_size: 64
  camera: corner
  dir: null                 # a folder of saved demos to use instead of recording

model:                      # torchrl_vg.video.DiffusersVideoModel
  pipeline_size: null       # H (or [H, W]) the pipeline trains at (null: its own default size; give the size it will plan at)
  pipeline_frames: null     # frames per clip, the start frame included (null: the pipeline's default)

train:                      # torchrl_vg.video.diffusers_video_model.finetune_diffusers_video_model (the whole denoiser, AdamW)
  steps: 1000
  minutes: 60               # time budget; training stops at whichever comes first
  batch_size: 2
  lr: 1.0e-5
  shift: 4                  # each clip is shifted by up to this many pixels (sample_clips' augmentation)
  first_frame_prob: 0.0     # share of clips that start at a demo's first frame
