"""Any diffusers image-to-video pipeline as the video model, and its fine-tuning on action-free demos.

:class:`DiffusersVideoModel` wraps a pipeline that takes an image (and a prompt where it has one) and
returns frames: the start frame is resized to the pipeline's size, the pipeline makes its video,
and the plan is the ``num_frames`` frames picked evenly from it (the pipeline's frame 0 is the start
frame, so that the plan starts one step after it and ends on its last frame, as
:func:`~torchrl_vg.expert_episode.episode_keyframes` plans a demo), resized to the start frame's size::

    pipeline frames  0 1 2 3 4 5 6 7 8        (9 frames, 0 = the start frame)
    plan (4 frames)    .   2   4   6   8      linspace(0, 8, 4 + 1)[1:]

Two families are fine-tuned (:func:`finetune_diffusers_video_model`, the whole denoiser; LoRA needs
``peft``, which this library does not depend on): Stable Video Diffusion (image only; its Euler
scheduler's v / epsilon loss, EDM log-normal noise levels for its continuous timesteps) and LTX-Video
image-to-video (image and prompt; flow matching, the first latent frame kept clean as the pipeline
conditions on it). Any other image-to-video pipeline (CogVideoX, Wan, ...) plans, untuned.

A real pipeline loads from a local folder only (:meth:`DiffusersVideoModel.from_pretrained`); make one
where the Hub is reachable, e.g. ``StableVideoDiffusionPipeline.from_pretrained(
"stabilityai/stable-video-diffusion-img2vid").save_pretrained("svd")``, then copy the folder here.
"""

from __future__ import annotations

import inspect
import logging
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from PIL import Image

from torchrl_vg.expert_episode import ExpertEpisode
from torchrl_vg.image_size import as_image_size
from torchrl_vg.progress import BudgetProgress
from torchrl_vg.video.resized import resize_frames
from torchrl_vg.video.training import sample_clips
from torchrl_vg.video_model import VideoModel

logger = logging.getLogger(__name__)

TINY_WORDS = "open the door close drawer press button push pick place put a an to of on in".split()


def _call_parameters(pipeline) -> dict[str, inspect.Parameter]:
    return dict(inspect.signature(type(pipeline).__call__).parameters)


def _denoiser(pipeline) -> torch.nn.Module:
    for name in ("unet", "transformer"):
        if isinstance(getattr(pipeline, name, None), torch.nn.Module):
            return getattr(pipeline, name)
    raise ValueError(f"{type(pipeline).__name__} has neither a unet nor a transformer to fine-tune")


class DiffusersVideoModel(VideoModel):
    """Plans with a diffusers image-to-video pipeline: start frame (and task text) in, ``num_frames`` frames out.

    Args:
        pipeline: a diffusers pipeline whose ``__call__`` takes ``image`` and ``num_frames`` (and
            ``prompt``, which then gets the task texts), e.g. ``StableVideoDiffusionPipeline``,
            ``LTXImageToVideoPipeline``, ``CogVideoXImageToVideoPipeline``, ``WanImageToVideoPipeline``.

    Keyword Args:
        num_frames: frames per plan (7), picked evenly from the pipeline's frames after the start frame.
        pipeline_size: ``H`` or ``(H, W)`` the pipeline makes videos at (default: its ``height`` /
            ``width`` defaults, e.g. SVD's 576x1024, else its denoiser's ``sample_size`` times the
            VAE's scale factor). The start frame is resized to it, the plan back to the start frame's size.
        pipeline_frames: frames per pipeline video, the start frame included (default: the denoiser's
            ``num_frames`` where it has one, else the pipeline's default); more than ``num_frames``.
        device, dtype: where and in what the pipeline runs (``pipeline.to``; default: as it is).
        num_inference_steps: denoising steps per plan (a call option too; default: the pipeline's).
        **pipeline_kwargs: passed to every pipeline call (e.g. ``guidance_scale``, ``motion_bucket_id``,
            ``decode_chunk_size``, ``max_sequence_length``).

    Examples:
        >>> import torch
        >>> model = DiffusersVideoModel(tiny_pipeline("svd"), num_frames=3, pipeline_size=16, num_inference_steps=2)
        >>> model.takes_prompt, model.pipeline_size, model.pipeline_frames
        (False, (16, 16), 8)
        >>> plan = model.generate(torch.zeros(2, 3, 32, 32, dtype=torch.uint8), ["open the door"] * 2,
        ...                       generator=torch.Generator().manual_seed(0))
        >>> plan.shape, plan.dtype
        (torch.Size([2, 3, 3, 32, 32]), torch.uint8)
    """

    def __init__(
        self,
        pipeline,
        *,
        num_frames: int = 7,
        pipeline_size: int | Sequence[int] | None = None,
        pipeline_frames: int | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
        num_inference_steps: int | None = None,
        **pipeline_kwargs: Any,
    ) -> None:
        params = _call_parameters(pipeline)
        if "image" not in params or "num_frames" not in params:
            raise ValueError(f"{type(pipeline).__name__} is not an image-to-video pipeline: its __call__ takes no image and num_frames")
        if not (isinstance(num_frames, int) and num_frames >= 1):
            raise ValueError(f"num_frames={num_frames!r} must be a positive int")
        self.pipeline, self.num_frames = pipeline, num_frames
        self.takes_prompt = "prompt" in params
        self.denoiser = _denoiser(pipeline)
        config = self.denoiser.config
        if pipeline_size is None:  # the pipeline's own defaults (SVD: 576x1024), else its denoiser's sample size
            defaults = tuple(params[k].default if k in params else None for k in ("height", "width"))
            sample, scale = getattr(config, "sample_size", None), getattr(pipeline, "vae_scale_factor", None)
            if all(isinstance(d, int) for d in defaults):
                pipeline_size = defaults
            elif isinstance(sample, int) and scale:
                pipeline_size = sample * scale
            else:
                raise ValueError(f"{type(pipeline).__name__} has no default size: give pipeline_size=(H, W)")
        self.pipeline_size = as_image_size(pipeline_size)
        if pipeline_frames is None:
            pipeline_frames = getattr(config, "num_frames", None) or params["num_frames"].default
        if not (isinstance(pipeline_frames, int) and pipeline_frames > num_frames):
            raise ValueError(f"pipeline_frames={pipeline_frames!r} must be an int above num_frames={num_frames}: "
                             "the plan is picked from the frames after the start frame")
        self.pipeline_frames = pipeline_frames
        self.num_inference_steps = num_inference_steps
        self.pipeline_kwargs = pipeline_kwargs
        if device is not None or dtype is not None:
            pipeline.to(device=device, dtype=dtype)
        pipeline.set_progress_bar_config(disable=True)
        for module in self._modules():
            module.eval()  # a pipeline built in code is in training mode: dropout (T5's) would change every plan

    def _modules(self) -> list[torch.nn.Module]:
        return [m for m in vars(self.pipeline).values() if isinstance(m, torch.nn.Module)]

    @classmethod
    def from_pretrained(cls, folder: str | Path, **kwargs: Any) -> "DiffusersVideoModel":
        """The pipeline saved in the local ``folder`` (``save_pretrained``), wrapped; nothing is downloaded.

        ``kwargs`` are :class:`DiffusersVideoModel`'s (``device`` and ``dtype`` load it there).

        Raises:
            FileNotFoundError: no folder, or no ``model_index.json`` in it.
            ValueError: the folder's pipeline is not an image-to-video one, or does not load.

        Examples:
            >>> import tempfile
            >>> with tempfile.TemporaryDirectory() as d:
            ...     tiny_pipeline("svd").save_pretrained(d)
            ...     DiffusersVideoModel.from_pretrained(d, num_frames=3).pipeline_frames
            8
            >>> DiffusersVideoModel.from_pretrained("no/such/folder")
            Traceback (most recent call last):
            ...
            FileNotFoundError: no diffusers pipeline folder at no/such/folder: save one with pipeline.save_pretrained(<folder>) where the Hub is reachable and copy it here
        """
        folder = Path(folder)
        if not folder.is_dir():
            raise FileNotFoundError(f"no diffusers pipeline folder at {folder}: save one with pipeline.save_pretrained(<folder>) "
                                    "where the Hub is reachable and copy it here")
        if not (folder / "model_index.json").is_file():
            raise FileNotFoundError(f"{folder} has no model_index.json: not a folder written by a diffusers pipeline's save_pretrained")
        dtype = kwargs.get("dtype")
        try:
            from diffusers import DiffusionPipeline  # here: it imports every diffusers model (PolicyEMA says why)

            pipeline = DiffusionPipeline.from_pretrained(folder, local_files_only=True, **({"dtype": dtype} if dtype else {}))
        except Exception as err:  # noqa: BLE001 - any failure to load gets the same message
            raise ValueError(f"{folder} does not load as a diffusers pipeline ({type(err).__name__}: {err})") from err
        logger.info("video model: %s from %s", type(pipeline).__name__, folder)
        return cls(pipeline, **kwargs)

    @property
    def device(self) -> torch.device:
        """Where the pipeline's denoiser is."""
        return next(self.denoiser.parameters()).device

    # -- the VideoModel interface ------------------------------------------------------------------
    def generate(
        self,
        pixels: torch.Tensor,
        tasks: Sequence[str],
        *,
        num_frames: int | None = None,
        generator: torch.Generator | None = None,
        num_inference_steps: int | None = None,
    ) -> torch.Tensor:
        """uint8 ``[B, T, 3, H, W]`` plans of the uint8 start frames ``[B, 3, H, W]`` (and tasks, for a prompt pipeline)."""
        self.check_inputs(pixels, tasks)
        n = num_frames or self.num_frames
        if n >= self.pipeline_frames:
            raise ValueError(f"num_frames={n} must be below pipeline_frames={self.pipeline_frames}")
        steps = num_inference_steps or self.num_inference_steps
        if generator is not None and generator.device != self.device:
            # some pipelines draw with torch.randn(device=...), which needs a generator on that device: one seeded from it
            seed = int(torch.randint(2**62, (1,), generator=generator))
            generator = torch.Generator(self.device).manual_seed(seed)
        kwargs = dict(self.pipeline_kwargs, image=self._images(pixels), height=self.pipeline_size[0], width=self.pipeline_size[1],
                      num_frames=self.pipeline_frames, generator=generator, output_type="pt")
        if steps is not None:
            kwargs["num_inference_steps"] = steps
        if self.takes_prompt:
            kwargs["prompt"] = list(tasks)
        with torch.no_grad():
            video = self.pipeline(**kwargs).frames  # [B, F, 3, h, w] in [0, 1]
        video = torch.as_tensor(video).float().clamp(0, 1).mul(255).round().to(torch.uint8).cpu()
        pick = torch.linspace(0, video.shape[1] - 1, n + 1).round().long()[1:]
        return resize_frames(video[:, pick], tuple(pixels.shape[-2:])).to(pixels.device)

    def _images(self, pixels: torch.Tensor) -> list[Image.Image]:
        small = resize_frames(pixels.cpu(), self.pipeline_size)
        return [Image.fromarray(frame.permute(1, 2, 0).numpy()) for frame in small]

    # -- training ----------------------------------------------------------------------------------
    def loss(self, frames: torch.Tensor, start: torch.Tensor, tasks: Sequence[str], *, generator: torch.Generator | None = None) -> torch.Tensor:
        """The denoiser's diffusion loss on uint8 clips: ``start`` ``[B, 3, H, W]`` and the
        ``pipeline_frames - 1`` frames after it, ``frames`` ``[B, F - 1, 3, H, W]`` (e.g.
        :func:`~torchrl_vg.video.training.sample_clips`), at any size (resized to the pipeline's).

        Raises:
            ValueError: a clip of another length, or a pipeline family that is not fine-tuned here.

        Examples:
            >>> import torch
            >>> model = DiffusersVideoModel(tiny_pipeline("svd"), num_frames=3, pipeline_size=16)
            >>> clip = torch.randint(0, 256, (1, 8, 3, 16, 16), dtype=torch.uint8)
            >>> model.loss(clip[:, 1:], clip[:, 0], ["open the door"]).shape
            torch.Size([])
        """
        self.check_inputs(start, tasks)
        if frames.shape[1] != self.pipeline_frames - 1:
            raise ValueError(f"frames hold {frames.shape[1]} frames after the start, the pipeline makes {self.pipeline_frames - 1}")
        video = resize_frames(torch.cat([start.unsqueeze(1), frames], 1).cpu(), self.pipeline_size)
        x = video.to(self.device).float().div(127.5).sub(1)  # [B, F, 3, h, w] in [-1, 1]
        name = type(self.pipeline).__name__
        if name.startswith("StableVideoDiffusion"):
            return self._svd_loss(x, video[:, 0], generator)
        if name.startswith("LTX") and "ImageToVideo" in name:
            return self._ltx_loss(x, list(tasks), generator)
        raise ValueError(f"fine-tuning {name} is not supported: StableVideoDiffusionPipeline and LTXImageToVideoPipeline are")

    def _randn(self, shape, generator, dtype=torch.float32) -> torch.Tensor:
        return torch.randn(shape, generator=generator).to(self.device, dtype)

    def _svd_loss(self, x: torch.Tensor, start: torch.Tensor, generator) -> torch.Tensor:
        """SVD: the latents noised to a level (EDM's log-normal one for continuous timesteps, else a
        training step), the start frame's latent and CLIP embedding beside them, the scheduler's target."""
        pipe, b, f = self.pipeline, x.shape[0], x.shape[1]
        vae, dtype = pipe.vae, self.denoiser.dtype
        defaults = _call_parameters(pipe)
        option = lambda key: self.pipeline_kwargs.get(key, defaults[key].default)  # noqa: E731
        aug = float(option("noise_aug_strength"))
        with torch.no_grad():
            latents = vae.encode(x.flatten(0, 1).to(vae.dtype)).latent_dist.sample(generator) * vae.config.scaling_factor
            latents = latents.unflatten(0, (b, f)).to(dtype)
            cond = x[:, 0] + aug * self._randn(x[:, 0].shape, generator)
            cond = vae.encode(cond.to(vae.dtype)).latent_dist.mode().to(dtype).unsqueeze(1).expand(-1, f, -1, -1, -1)
            image_embeds = pipe._encode_image([Image.fromarray(s.permute(1, 2, 0).numpy()) for s in start], self.device, 1, False)
            time_ids = pipe._get_add_time_ids(int(option("fps")) - 1, option("motion_bucket_id"), aug, dtype, b, 1, False).to(self.device)
        scheduler = pipe.scheduler.config
        if scheduler.get("timestep_type") == "continuous":  # EDM: log sigma ~ N(0.7, 1.6^2), timestep 0.25 log sigma
            sigma = (0.7 + 1.6 * self._randn((b,), generator)).exp()
            timestep = 0.25 * sigma.log()
        else:
            alphas = pipe.scheduler.alphas_cumprod
            t = torch.randint(0, scheduler.num_train_timesteps, (b,), generator=generator)
            sigma, timestep = ((1 - alphas[t]) / alphas[t]).sqrt().to(self.device), t.to(self.device)
        s = sigma.view(b, 1, 1, 1, 1)
        noise = self._randn(latents.shape, generator, dtype)
        noisy = (latents + s * noise) / (s**2 + 1).sqrt()  # = sqrt(a) x0 + sqrt(1 - a) eps, the scaled model input
        out = self.denoiser(torch.cat([noisy.to(dtype), cond], 2), timestep.to(dtype), encoder_hidden_states=image_embeds,
                            added_time_ids=time_ids).sample
        kind = scheduler.prediction_type
        target = {"epsilon": noise, "v_prediction": (noise - s * latents) / (s**2 + 1).sqrt()}.get(kind)
        if target is None:
            raise ValueError(f"the scheduler's prediction_type={kind!r} is not fine-tuned here (epsilon or v_prediction)")
        return F.mse_loss(out.float(), target.float())

    def _ltx_loss(self, x: torch.Tensor, tasks: list[str], generator) -> torch.Tensor:
        """LTX image-to-video: flow matching (noisy = (1 - s) x0 + s eps, target eps - x0) on every
        latent frame but the first, which stays clean as the pipeline conditions on it."""
        pipe, b, dtype = self.pipeline, x.shape[0], self.denoiser.dtype
        vae, cfg = pipe.vae, self.denoiser.config
        with torch.no_grad():
            latents = vae.encode(x.transpose(1, 2).to(vae.dtype)).latent_dist.sample(generator)  # [B, C, f, h, w]
            latents = pipe._normalize_latents(latents, vae.latents_mean, vae.latents_std).to(dtype)
            kwargs = {k: self.pipeline_kwargs[k] for k in ("max_sequence_length",) if k in self.pipeline_kwargs}
            embeds, mask, _, _ = pipe.encode_prompt(tasks, do_classifier_free_guidance=False, device=self.device, **kwargs)
        lf, lh, lw = latents.shape[2:]
        first = torch.zeros(b, 1, lf, lh, lw, device=self.device)
        first[:, :, 0] = 1.0
        sigma = torch.rand(b, generator=generator).to(self.device).view(b, 1, 1, 1, 1)
        noise = self._randn(latents.shape, generator, dtype)
        noisy = first * latents + (1 - first) * ((1 - sigma) * latents + sigma * noise)
        packed = pipe._pack_latents(noisy, cfg.patch_size, cfg.patch_size_t)
        token_first = pipe._pack_latents(first, cfg.patch_size, cfg.patch_size_t).squeeze(-1)
        timestep = sigma.view(b, 1) * 1000 * (1 - token_first)  # the conditioning frame's tokens at t = 0, as the pipeline
        frame_rate = float(self.pipeline_kwargs.get("frame_rate", 25))
        scale = (pipe.vae_temporal_compression_ratio / frame_rate, pipe.vae_spatial_compression_ratio, pipe.vae_spatial_compression_ratio)
        out = self.denoiser(hidden_states=packed, encoder_hidden_states=embeds, timestep=timestep, encoder_attention_mask=mask,
                            num_frames=lf, height=lh, width=lw, rope_interpolation_scale=scale, return_dict=False)[0]
        target = pipe._pack_latents(noise - latents, cfg.patch_size, cfg.patch_size_t)
        error = (out.float() - target.float()).pow(2).mean(-1)
        keep = 1 - token_first
        return (error * keep).sum() / keep.sum()

    def __repr__(self) -> str:
        return (f"DiffusersVideoModel({type(self.pipeline).__name__}, {self.pipeline_frames} frames at {self.pipeline_size}, "
                f"plans of {self.num_frames})")


def finetune_diffusers_video_model(
    model: DiffusersVideoModel,
    episodes: Sequence[ExpertEpisode],
    *,
    steps: int,
    time_budget_s: float | None = None,
    batch_size: int = 2,
    lr: float = 1e-5,
    shift: int = 4,
    first_frame_prob: float = 0.0,
    seed: int = 0,
    progress: bool = True,
) -> dict:
    """Fine-tunes ``model``'s whole denoiser on clips of the demos' frames; returns ``{"steps", "loss", "seconds"}``.

    Each clip is a random start frame of a demo and ``pipeline_frames - 1`` frames spaced from it to
    the demo's end (:func:`~torchrl_vg.video.training.sample_clips`, with its ``shift`` and
    ``first_frame_prob``), so that the pipeline learns the spacing its plans are picked from. The
    VAE and the image / text encoders stay frozen; AdamW on the denoiser, for ``steps`` steps or
    ``time_budget_s`` seconds, whichever comes first; ``loss`` is the mean of the last 10 steps.
    Train a float32 pipeline (bf16 weights barely move at small learning rates).

    Examples:
        >>> import torch
        >>> from torchrl_vg.expert_episode import ExpertEpisode
        >>> ep = ExpertEpisode(torch.randint(0, 256, (12, 3, 16, 16), dtype=torch.uint8), "t", "open the door")
        >>> model = DiffusersVideoModel(tiny_pipeline("svd"), num_frames=3, pipeline_size=16, num_inference_steps=2)
        >>> stats = finetune_diffusers_video_model(model, [ep], steps=2, progress=False)
        >>> stats["steps"], stats["loss"] > 0
        (2, True)
    """
    if not episodes:
        raise ValueError("no demos to fine-tune on")
    if not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"steps={steps!r} must be a positive int")
    denoiser = model.denoiser
    for module in model._modules():
        module.requires_grad_(False)
    denoiser.requires_grad_(True).train()
    opt = torch.optim.AdamW([p for p in denoiser.parameters() if p.requires_grad], lr=lr)
    generator = torch.Generator().manual_seed(seed)
    bar = BudgetProgress(steps, budget_s=time_budget_s, desc="fine-tune video model", disable=not progress)
    start_time, losses, step = time.perf_counter(), [], 0
    budget = math.inf if time_budget_s is None else float(time_budget_s)
    try:
        while step < steps and time.perf_counter() - start_time < budget:
            start, frames, tasks = sample_clips(episodes, batch_size, model.pipeline_frames - 1, shift=shift,
                                                first_frame_prob=first_frame_prob, generator=generator)
            loss = model.loss(frames, start, tasks, generator=generator)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"the video model's loss is {loss.item()} at step {step}: lower lr={lr}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(denoiser.parameters(), 1.0)
            opt.step()
            step += 1
            losses.append(loss.item())
            bar.update(elapsed_s=time.perf_counter() - start_time)
            bar.set_postfix_str(f"loss {losses[-1]:.4f}", refresh=False)
    finally:
        bar.close()
        denoiser.eval().requires_grad_(False)
    seconds = time.perf_counter() - start_time
    mean = sum(losses[-10:]) / len(losses[-10:]) if losses else float("nan")
    logger.info("video model: %s fine-tuned for %d steps (%.0f s), loss %.4f", type(model.pipeline).__name__, step, seconds, mean)
    return {"steps": step, "loss": mean, "seconds": seconds}


def tiny_pipeline(kind: str = "svd", *, seed: int = 0):
    """A randomly initialised, tiny image-to-video pipeline for tests and examples (no download).

    ``"svd"``: ``StableVideoDiffusionPipeline`` (image only), 16x16 (``pipeline_size=16``; its
    default is SVD's 576x1024), 8 frames, an Euler scheduler
    configured as SVD's (v-prediction, continuous timesteps, Karras sigmas); ``"ltx"``:
    ``LTXImageToVideoPipeline`` (image and prompt), 32x32, 9 frames, a tiny T5 and a word-level
    tokenizer of :data:`TINY_WORDS` built in memory.

    Examples:
        >>> type(tiny_pipeline("svd")).__name__, type(tiny_pipeline("ltx")).__name__
        ('StableVideoDiffusionPipeline', 'LTXImageToVideoPipeline')
    """
    import diffusers

    if kind not in ("svd", "ltx"):
        raise ValueError(f"kind={kind!r} is unknown; use 'svd' or 'ltx'")
    with torch.random.fork_rng():  # the random weights; the caller's stream is left as it was
        torch.manual_seed(seed)
        return _tiny_svd(diffusers) if kind == "svd" else _tiny_ltx(diffusers)


def _tiny_svd(diffusers):
    from transformers import CLIPImageProcessor, CLIPVisionConfig, CLIPVisionModelWithProjection

    unet = diffusers.UNetSpatioTemporalConditionModel(
        sample_size=8, in_channels=8, out_channels=4, block_out_channels=(32, 64), layers_per_block=1,
        down_block_types=("CrossAttnDownBlockSpatioTemporal", "DownBlockSpatioTemporal"),
        up_block_types=("UpBlockSpatioTemporal", "CrossAttnUpBlockSpatioTemporal"),
        addition_time_embed_dim=4, projection_class_embeddings_input_dim=12, cross_attention_dim=16, num_attention_heads=(2, 4), num_frames=8,
    )
    vae = diffusers.AutoencoderKLTemporalDecoder(block_out_channels=(32, 32), down_block_types=("DownEncoderBlock2D",) * 2, latent_channels=4)
    encoder = CLIPVisionModelWithProjection(CLIPVisionConfig(
        hidden_size=16, projection_dim=16, num_hidden_layers=1, num_attention_heads=2, intermediate_size=32, image_size=224, patch_size=32,
    ))
    scheduler = diffusers.EulerDiscreteScheduler(
        beta_schedule="scaled_linear", beta_start=0.00085, beta_end=0.012, prediction_type="v_prediction", use_karras_sigmas=True,
        sigma_min=0.002, sigma_max=700.0, timestep_type="continuous", timestep_spacing="leading", steps_offset=1,
    )
    processor = CLIPImageProcessor(size={"shortest_edge": 224}, crop_size=224)
    return diffusers.StableVideoDiffusionPipeline(vae=vae, image_encoder=encoder, unet=unet, scheduler=scheduler, feature_extractor=processor)


def _tiny_ltx(diffusers):
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast, T5Config, T5EncoderModel

    words = ["<pad>", "</s>", "<unk>", *TINY_WORDS]
    backend = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    backend.pre_tokenizer = pre_tokenizers.Whitespace()
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=backend, pad_token="<pad>", eos_token="</s>", unk_token="<unk>", model_max_length=16)
    text = T5EncoderModel(T5Config(vocab_size=len(words), d_model=16, d_kv=8, d_ff=32, num_layers=1, num_heads=2,
                                   relative_attention_num_buckets=8))
    vae = diffusers.AutoencoderKLLTXVideo(
        latent_channels=8, block_out_channels=(8,) * 4, decoder_block_out_channels=(8,) * 4, layers_per_block=(1,) * 5,
        decoder_layers_per_block=(1,) * 5, spatio_temporal_scaling=(True, True, False, False),
        decoder_spatio_temporal_scaling=(True, True, False, False), decoder_inject_noise=(False,) * 5, upsample_residual=(False,) * 4,
        upsample_factor=(1,) * 4, patch_size=1, patch_size_t=1,
    )
    transformer = diffusers.LTXVideoTransformer3DModel(in_channels=8, out_channels=8, num_attention_heads=2, attention_head_dim=8,
                                                       cross_attention_dim=16, num_layers=1, caption_channels=16)
    return diffusers.LTXImageToVideoPipeline(scheduler=diffusers.FlowMatchEulerDiscreteScheduler(), vae=vae, text_encoder=text,
                                             tokenizer=tokenizer, transformer=transformer)
