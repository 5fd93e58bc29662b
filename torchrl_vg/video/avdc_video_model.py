"""A text-conditioned video diffusion model in AVDC's design, trained from action-free demo videos.

The denoiser (:class:`~torchrl_vg.video.avdc_unet.AVDCUnet`) sees the noisy future frames beside the
start frame; the text embedding joins the step embedding. Diffusion follows AVDC: 100 steps, cosine
schedule (diffusers' ``squaredcos_cap_v2``), v-prediction, min-SNR(5) loss weights (floored at 1,
see ``loss_weighting``), targets in
[-1, 1] and the start frame in [0, 1] (as AVDC feeds it, so that its checkpoint works unchanged),
10 % text dropout for classifier-free guidance; DDIM sampling from diffusers. Two options leave
AVDC's recipe for small CPU budgets (``residual=True, prediction_type="sample"``: the network predicts
the future frames' differences from the start frame), which the CPU configs use.
"""

from __future__ import annotations

import dataclasses

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from torch import nn

from torchrl_vg.acceleration import autocast, resolve_autocast_dtype
from torchrl_vg.image_size import as_image_size
from torchrl_vg.video.avdc_unet import AVDCUnet, AVDCUnetConfig
from torchrl_vg.video.text import MiniLMTextEncoder
from torchrl_vg.video_model import VideoModel

logger = logging.getLogger(__name__)

TextEncoder = Callable[[Sequence[str]], torch.Tensor]

PRESETS: dict[str, AVDCUnetConfig] = {
    # AVDC's Meta-World UnetMW (CLIP ViT-B/32 text, 128x128, 7 frames): 201M parameters.
    "avdc": AVDCUnetConfig(),
    # CPU, 64x64, MiniLM text: the same blocks, narrow and shallow (3.4M parameters; a train step
    # of 8 clips of 7 frames takes ~2 s on 2 cores: the full-resolution convolutions dominate).
    "small": AVDCUnetConfig(
        model_channels=16,
        channel_mult=(1, 2, 4, 4),
        num_res_blocks=1,
        attention_resolutions=(8,),
        num_head_channels=16,
        text_dim=384,
        perceiver_depth=1,
        perceiver_latents=16,
        perceiver_heads=4,
        perceiver_dim_head=32,
        max_text_len=64,
    ),
}

# CPU, 64x64: "small" run at 32x32 on 2x2 pixel patches, twice as wide (7.5M parameters) and faster
# per step than "small" (2.1 vs 2.9 s per step of 8 clips on one core)
PRESETS["small_p2"] = dataclasses.replace(
    PRESETS["small"], patch_size=2, model_channels=32, attention_resolutions=(4,), num_head_channels=32,
)

# tests and examples: the small preset with one level and no attention (1.9M parameters, most in the
# text projections; a fraction of a second per step at 8x8)
PRESETS["tiny"] = dataclasses.replace(
    PRESETS["small"], channel_mult=(1,), attention_resolutions=(), num_head_channels=8, perceiver_latents=2,
    perceiver_heads=1, perceiver_dim_head=8, max_text_len=8,
)



def preset_config(preset: str, text_encoder: TextEncoder | None = None) -> AVDCUnetConfig:
    """The UNet config of ``preset`` with the text width of ``text_encoder`` (``None``: MiniLM's 384,
    the models' offline default): e.g. the ``avdc`` sizes trained here without CLIP's weights.
    The width of an encoder is its ``dim``.

    Examples:
        >>> preset_config("avdc").text_dim, PRESETS["avdc"].text_dim, preset_config("small").text_dim
        (384, 512, 384)
    """
    if preset not in PRESETS:
        raise ValueError(f"preset={preset!r} is unknown; use one of {sorted(PRESETS)}")
    width = 384 if text_encoder is None else int(text_encoder.dim)
    return dataclasses.replace(PRESETS[preset], text_dim=width)


_EMA_PREFIX = "ema_model.model."  # AVDC checkpoint: ckpt["ema"] (ema_pytorch) -> GoalGaussianDiffusion.model


def spread_frames(total: int, n: int) -> list[int]:
    """Indices of ``n`` of a plan's ``total`` frames, evenly spread and ending at its last (its completion).

    Examples:
        >>> spread_frames(7, 7), spread_frames(7, 3), spread_frames(7, 1)
        ([0, 1, 2, 3, 4, 5, 6], [1, 4, 6], [6])
    """
    if not 1 <= n <= total:
        raise ValueError(f"n={n!r} frames of a {total}-frame plan: give 1 <= n <= {total}")
    return [round((k + 1) * total / n) - 1 for k in range(n)]


class AVDCVideoModel(nn.Module, VideoModel):
    """Imagines ``num_frames`` future frames from a start frame and a task text.

    Args:
        preset: ``"avdc"`` (AVDC's sizes and parameter names), ``"small"`` (CPU), ``"small_p2"``
            (CPU: ``small`` on 2x2 pixel patches, twice as wide and faster per step), ``"tiny"`` (tests
            and examples), or a config.

    Keyword Args:
        image_size: ``H`` or ``(H, W)``; divisible by the UNet's downsampling.
        num_frames: frames per plan (7).
        text_encoder: ``texts -> [B, L, text_dim]`` (e.g. :class:`~torchrl_vg.video.text.MiniLMTextEncoder`
            for ``small``, :class:`~torchrl_vg.video.text.CLIPTextEncoder` for ``avdc``); created
            on first use for ``small`` if not given.
        num_inference_steps: DDIM steps of :meth:`generate` (a call option too).
        guidance_weight: classifier-free guidance ``w`` (0: off); eps = (1 + w) cond - w uncond.
        cond_drop_prob: probability of training a sample without its text (0.1).
        loss_weighting: weights of the v-loss per step, as weights on the x0 error times
            ``1 / (snr + 1)``: ``"min_snr"`` is ``min(snr, 5)`` (AVDC / diffusers), which leaves the
            noisiest steps with weights ~1e-7, so that the first DDIM steps of sampling (t = 99, 89)
            are barely trained; ``"truncated_min_snr"`` (default) is ``max(min(snr, 5), 1)``: the
            same at low noise, weight ~1 on the x0 error at high noise. Only training uses it.
        residual: diffuse the future frames' differences from the start frame instead of the frames
            (not AVDC's; ``False`` keeps its checkpoints working). What does not move is then zero,
            so that the plan starts from a copy of the start frame and the network spends its
            training on the motion: at high noise the frames model predicts worse than a copy of
            the start frame for its first thousands of CPU steps (x0 error 0.041 vs 0.037 after
            2,316 steps of ``small`` on door-open).
        prediction_type: what the network predicts: ``"v_prediction"`` (AVDC's) or ``"sample"``
            (the clean frames, or their differences with ``residual``). A v-predicting network
            must turn its output from noise-like at low noise to frame-like at high noise with
            the step; a small network does that badly for thousands of steps and leaks the input
            noise into its high-noise predictions, which fix a plan's layout. ``"sample"`` has one
            target at every step. Training weights its error with the same ``loss_weighting``.
            Measured (``small``, door-open, 64x64; x0 error at t = 99 / 39 / 9): v on the frames
            after 2,316 steps 0.041 / 0.014 / 0.005; ``residual`` + ``"sample"`` after 2,800 steps
            0.023 / 0.009 / 0.005, and its plans are free of the v model's pixel noise.
        reference_plan: give the network a reference plan beside the start frame (``True``; not AVDC's;
            ``None``: the config's ``reference_plan``): :meth:`loss`, :meth:`generate` and
            :meth:`denoising_error` then take ``reference=`` frames (e.g. the nearest demo's plan,
            :class:`~torchrl_vg.video.NearestDemoVideoModel`; :class:`~torchrl_vg.video.RetrievalEditVideoModel`
            passes it), and the model diffuses the plan's differences from the reference (whatever
            ``residual`` says). Its last convolution starts at zero, so that an untrained model
            with ``prediction_type="sample"`` returns the reference (a v-predicting one does not:
            v = 0 leaves the noise in), and training (on leave-one-out references, see
            :func:`~torchrl_vg.video.training.train_video_model`) learns to correct it toward the
            start frame's layout.
        precision: the UNet's forward pass: ``"fp32"``, ``"bf16"`` (autocast; the weights, the
            loss and the sampler's arithmetic stay float32) or ``"auto"`` (default: bf16 where the
            CPU or GPU runs it in hardware; see :mod:`torchrl_vg.acceleration`). Not stored in
            checkpoints; settable later (``model.precision = "fp32"``). bf16 vs fp32 train steps:
            ``bench/video_speed.py --train --threads 1``.

    Examples:
        >>> import torch
        >>> from torchrl_vg.video.avdc_unet import AVDCUnetConfig
        >>> cfg = AVDCUnetConfig(model_channels=32, channel_mult=(1, 2), num_res_blocks=1, attention_resolutions=(2,),
        ...     text_dim=8, perceiver_depth=1, perceiver_latents=4, perceiver_heads=2, perceiver_dim_head=8)
        >>> model = AVDCVideoModel(cfg, image_size=16, num_frames=3, text_encoder=lambda texts: torch.ones(len(texts), 1, 8),
        ...     num_inference_steps=2)
        >>> start = torch.zeros(2, 3, 16, 16, dtype=torch.uint8)
        >>> model.generate(start, ["open the door"] * 2).shape
        torch.Size([2, 3, 3, 16, 16])
        >>> model.loss(torch.zeros(2, 3, 3, 16, 16, dtype=torch.uint8), start, ["open the door"] * 2).shape
        torch.Size([])
    """

    def __init__(
        self,
        preset: str | AVDCUnetConfig = "small",
        *,
        image_size: int | Sequence[int] = 64,
        num_frames: int = 7,
        text_encoder: TextEncoder | None = None,
        num_train_timesteps: int = 100,
        num_inference_steps: int = 10,
        guidance_weight: float = 0.0,
        cond_drop_prob: float = 0.1,
        loss_weighting: str = "truncated_min_snr",
        residual: bool = False,
        prediction_type: str = "v_prediction",
        reference_plan: bool | None = None,
        precision: str = "auto",
    ) -> None:
        super().__init__()
        resolve_autocast_dtype(precision)  # checks the name
        self.precision = precision
        if isinstance(preset, str):
            if preset not in PRESETS:
                raise ValueError(f"preset={preset!r} is unknown; use one of {sorted(PRESETS)} or an AVDCUnetConfig")
            self.preset_name, config = preset, PRESETS[preset]
        else:
            self.preset_name, config = "custom", preset
        if reference_plan is not None and bool(reference_plan) != config.reference_plan:
            config = dataclasses.replace(config, reference_plan=bool(reference_plan))
        self.net = AVDCUnet(config)
        self.image_size = as_image_size(image_size)
        factor = self.net.downsampling
        if any(s % factor for s in self.image_size):
            raise ValueError(
                f"image_size={self.image_size} must be divisible by {factor} (patches of {config.patch_size}, then the UNet "
                f"halves it {len(config.channel_mult) - 1} times)"
            )
        if not (isinstance(num_frames, int) and num_frames >= 1):
            raise ValueError(f"num_frames={num_frames!r} must be a positive int")
        self.num_frames = num_frames
        self.text_encoder = text_encoder
        self.guidance_weight, self.cond_drop_prob = float(guidance_weight), float(cond_drop_prob)
        self.residual = bool(residual)
        if prediction_type not in ("v_prediction", "sample"):
            raise ValueError(f"prediction_type={prediction_type!r} must be 'v_prediction' (AVDC's) or 'sample'")
        self.prediction_type = prediction_type
        # differences of two frames in [-1, 1] lie in [-2, 2]
        self.noise_scheduler = DDPMScheduler(
            num_train_timesteps=num_train_timesteps, beta_schedule="squaredcos_cap_v2", prediction_type=prediction_type, clip_sample=True,
            clip_sample_range=2.0 if self.residual or self.net.config.reference_plan else 1.0,
        )
        # "trailing" spacing starts sampling at the last training step (t = 99), where the cosine
        # schedule has no signal left, as AVDC's DDIM does; "leading" would start at t = 90.
        self._sampler = DDIMScheduler.from_config(self.noise_scheduler.config, timestep_spacing="trailing")
        self.num_inference_steps = self._check_steps(num_inference_steps)
        alphas = self.noise_scheduler.alphas_cumprod
        snr = alphas / (1 - alphas)
        if loss_weighting not in ("min_snr", "truncated_min_snr"):
            raise ValueError(f"loss_weighting={loss_weighting!r} must be 'min_snr' or 'truncated_min_snr'")
        x0_weight = snr.clamp(max=5.0) if loss_weighting == "min_snr" else snr.clamp(min=1.0, max=5.0)
        self.loss_weighting = loss_weighting
        # the error of a v prediction is sqrt(snr + 1) times that of the x0 it implies
        self.register_buffer("loss_weight", x0_weight / (snr + 1) if prediction_type == "v_prediction" else x0_weight, persistent=False)

    # -- pieces -----------------------------------------------------------------------------------
    def _check_steps(self, steps: int) -> int:
        total = self.noise_scheduler.config.num_train_timesteps
        if not (isinstance(steps, int) and 1 <= steps <= total):
            raise ValueError(f"num_inference_steps={steps!r} must be in [1, {total}]")
        return steps

    def embed_text(self, tasks: Sequence[str]) -> torch.Tensor:
        if self.text_encoder is None:
            if self.net.config.text_dim != 384:
                raise ValueError(
                    f"this model needs {self.net.config.text_dim}-d text embeddings: pass text_encoder= "
                    "(CLIPTextEncoder(path) for the avdc preset)"
                )
            self.text_encoder = MiniLMTextEncoder()
        emb = self.text_encoder(list(tasks)).to(self.loss_weight.device)
        if emb.ndim != 3 or emb.shape[-1] != self.net.config.text_dim:
            raise ValueError(f"the text encoder gave {tuple(emb.shape)}; the model needs [B, L, {self.net.config.text_dim}]")
        return emb

    def _check_frames(self, frames: torch.Tensor, name: str) -> None:
        if frames.dtype != torch.uint8 or frames.shape[-3] != 3 or tuple(frames.shape[-2:]) != self.image_size:
            raise ValueError(f"{name} must be uint8 [..., 3, {self.image_size[0]}, {self.image_size[1]}], got {frames.dtype} {tuple(frames.shape)}")

    @property
    def reference_plan(self) -> bool:
        """Whether the model plans from a reference plan (``reference=``) beside the start frame."""
        return self.net.config.reference_plan

    def _reference(self, reference: torch.Tensor | None, b: int, n: int, device: torch.device) -> torch.Tensor | None:
        """The checked reference plan in [-1, 1], ``[B, 3 * n, H, W]`` (``None`` for models without one)."""
        if reference is None:
            if self.reference_plan:
                raise ValueError(
                    "this video model plans from a reference plan: pass reference= (uint8 [B, T, 3, H, W], e.g. a "
                    "NearestDemoVideoModel plan) or wrap it in RetrievalEditVideoModel"
                )
            return None
        if not self.reference_plan:
            raise ValueError("reference= needs a video model built with reference_plan=True; this one plans from the start frame alone")
        self._check_frames(reference, "reference")
        if tuple(reference.shape[:2]) != (b, n):
            raise ValueError(f"reference must hold {n} frames for each of the {b} start frames, got {tuple(reference.shape)}")
        return reference.to(device).float().div(127.5).sub(1).reshape(b, 3 * n, *self.image_size)

    def _base(self, start: torch.Tensor, n: int, reference: torch.Tensor | None = None) -> torch.Tensor | float:
        """What the diffused frames are relative to: the reference plan (in [-1, 1], from
        :meth:`_reference`) when there is one, else the start frame repeated ``n`` times in [-1, 1]
        (``residual``), else 0."""
        if reference is not None:
            return reference
        return start.float().div(127.5).sub(1).repeat(1, n, 1, 1) if self.residual else 0.0

    def _denoise(
        self, noisy: torch.Tensor, start: torch.Tensor, t: torch.Tensor, text: torch.Tensor, reference: torch.Tensor | None = None
    ) -> torch.Tensor:
        device = noisy.device
        with autocast(device, resolve_autocast_dtype(self.precision, device)):
            out = self.net(torch.cat([noisy, start], dim=1), t, text, reference)
        return out.float()

    def loss(self, frames: torch.Tensor, start: torch.Tensor, tasks: Sequence[str], *, reference: torch.Tensor | None = None) -> torch.Tensor:
        """The training loss for uint8 clips: ``frames`` ``[B, T, 3, H, W]`` after ``start`` ``[B, 3, H, W]``
        (and, for ``reference_plan`` models, their ``reference`` plans ``[B, T, 3, H, W]``)."""
        self._check_frames(frames, "frames")
        self._check_frames(start, "start")
        device = self.loss_weight.device  # uint8 clips move to the model once per batch, then become float there
        frames, start = frames.to(device, non_blocking=True), start.to(device, non_blocking=True)
        b, t = frames.shape[:2]
        ref = self._reference(reference, b, t, device)
        x0 = frames.float().div(127.5).sub(1).reshape(b, 3 * t, *self.image_size) - self._base(start, t, ref)
        cond = start.float().div(255)
        text = self.embed_text(tasks)
        if self.training and self.cond_drop_prob > 0:
            keep = (torch.rand(b, 1, 1, device=text.device) >= self.cond_drop_prob).float()
            text = text * keep
        noise = torch.randn_like(x0)
        steps = torch.randint(0, self.noise_scheduler.config.num_train_timesteps, (b,), device=x0.device)
        noisy = self.noise_scheduler.add_noise(x0, noise, steps)
        target = self.noise_scheduler.get_velocity(x0, noise, steps) if self.prediction_type == "v_prediction" else x0
        error = (self._denoise(noisy, cond, steps, text, ref) - target).pow(2).mean(dim=(1, 2, 3))
        return (error * self.loss_weight[steps]).mean()

    @torch.no_grad()
    def denoising_error(
        self,
        frames: torch.Tensor,
        start: torch.Tensor,
        tasks: Sequence[str],
        steps: Sequence[int],
        *,
        generator: torch.Generator | None = None,
        reference: torch.Tensor | None = None,
    ) -> dict[int, float]:
        """Mean squared error (in [-1, 1] units) of the frames the network predicts from ``frames``
        noised to each of ``steps``, whatever it predicts (v or the sample, frames or differences).

        The reference is :meth:`copy_error`, the error of repeating the start frame: a network
        that does worse at high noise fixes a poor layout for every plan it samples.

        Examples:
            >>> import torch
            >>> model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=lambda t: torch.ones(len(t), 1, 384))
            >>> clip = torch.randint(0, 256, (2, 2, 3, 8, 8), dtype=torch.uint8)
            >>> sorted(model.denoising_error(clip, clip[:, 0], ["open the door"] * 2, [0, 99]))
            [0, 99]
        """
        self._check_frames(frames, "frames")
        self._check_frames(start, "start")
        b, n = frames.shape[:2]
        device = self.loss_weight.device
        full = frames.to(device).float().div(127.5).sub(1).reshape(b, 3 * n, *self.image_size)
        ref = self._reference(reference, b, n, device)
        cond, base = start.to(device).float().div(255), self._base(start.to(device), n, ref)
        text = self.embed_text(tasks)
        errors = {}
        for t in steps:
            step = torch.full((b,), int(t), device=device)
            noise = torch.randn(full.shape, generator=generator).to(device)
            noisy = self.noise_scheduler.add_noise(full - base, noise, step)
            out = self._denoise(noisy, cond, step, text, ref)
            alpha = self.noise_scheduler.alphas_cumprod[int(t)]
            x0 = out if self.prediction_type == "sample" else alpha.sqrt() * noisy - (1 - alpha).sqrt() * out
            errors[int(t)] = (x0 + base).clamp(-1, 1).sub(full).pow(2).mean().item()
        return errors

    @staticmethod
    def copy_error(frames: torch.Tensor, start: torch.Tensor) -> float:
        """Mean squared error (in [-1, 1] units) of a plan that repeats the start frame.

        Examples:
            >>> import torch
            >>> start = torch.zeros(1, 3, 8, 8, dtype=torch.uint8)
            >>> AVDCVideoModel.copy_error(start[:, None].expand(-1, 2, -1, -1, -1), start)
            0.0
        """
        return (frames.float() - start.float().unsqueeze(1)).div(127.5).pow(2).mean().item()

    # -- the VideoModel interface ------------------------------------------------------------------
    @torch.no_grad()
    def generate(
        self,
        pixels: torch.Tensor,
        tasks: Sequence[str],
        *,
        num_frames: int | None = None,
        generator: torch.Generator | None = None,
        num_inference_steps: int | None = None,
        init: torch.Tensor | None = None,
        strength: float = 1.0,
        reference: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Samples a plan by DDIM; with ``init``, edits a given plan instead (SDEdit).

        Keyword Args:
            num_frames: frames of the plan, spread from the start frame to the task's completion (default: the
                model's ``num_frames``, the clip length it trained on). Fewer: keyframes of a plan of its own length,
                spread up to its last frame (:func:`spread_frames`; with ``init`` or ``reference``, whose frames are
                given, an n-frame clip: :class:`~torchrl_vg.video.RetrievalEditVideoModel` edits whole plans
                instead); more: sampled as a longer clip (not trained).
            num_inference_steps: DDIM steps of the whole schedule (default: the model's).
            init: uint8 ``[B, T, 3, H, W]`` frames to start from (e.g. the plan of a
                :class:`~torchrl_vg.video.NearestDemoVideoModel`): they are noised to the step
                ``strength`` of the way up the schedule and denoised from there, conditioned on
                ``pixels`` and ``tasks``, so that the plan keeps their motion and takes the start
                frame's layout (SDEdit, Meng et al. 2022). ``strength=1`` noises it to the last
                step, where the cosine schedule leaves next to no signal (plain sampling).
            strength: the fraction of the DDIM steps run from ``init`` (in (0, 1]; at least one step).
            reference: the reference plan, uint8 ``[B, T, 3, H, W]``, of a ``reference_plan`` model
                (required there, refused elsewhere).
        """
        self.check_inputs(pixels, tasks)
        self._check_frames(pixels, "pixels")
        n = num_frames or self.num_frames
        if not 0.0 < float(strength) <= 1.0:
            raise ValueError(f"strength={strength!r} must be in (0, 1]: the fraction of the DDIM steps run from init")
        if strength != 1.0 and init is None:
            raise ValueError(f"strength={strength!r} needs init= (the frames to edit); without init, sampling starts from noise")
        if n < self.num_frames and init is None and reference is None:
            # A plan of n frames still ends at the task's completion (the VideoModel contract; a closed-loop replan asks
            # for the frames left). The model was trained on clips of num_frames keyframes up to the demo's end: it
            # samples such a plan and n of its frames are kept, spread up to its last. Sampled as an n-frame clip, its
            # temporal layers saw a clip length they never trained on and the plan did not reach completion.
            plan = self.generate(pixels, tasks, generator=generator, num_inference_steps=num_inference_steps)
            return plan[:, spread_frames(self.num_frames, n)]
        steps = self.num_inference_steps if num_inference_steps is None else self._check_steps(num_inference_steps)
        b, device = pixels.shape[0], self.loss_weight.device
        cond = pixels.to(device).float().div(255)
        ref = self._reference(reference, b, n, device)
        base = self._base(pixels.to(device), n, ref)
        text = self.embed_text(tasks)
        sample = torch.randn(b, 3 * n, *self.image_size, generator=generator).to(device)
        self._sampler.set_timesteps(steps, device=device)
        timesteps = self._sampler.timesteps
        if init is not None:
            self._check_frames(init, "init")
            if tuple(init.shape[:2]) != (b, n):
                raise ValueError(f"init must hold {n} frames for each of the {b} start frames, got {tuple(init.shape)}")
            # as diffusers' img2img pipelines: run the last round(steps * strength) steps of the schedule
            timesteps = timesteps[steps - max(1, round(steps * float(strength))):]
            x0 = init.to(device).float().div(127.5).sub(1).reshape(b, 3 * n, *self.image_size) - base
            sample = self.noise_scheduler.add_noise(x0, sample, timesteps[:1].expand(b))
        for t in timesteps:
            step = t.expand(b).to(device)
            out = self._denoise(sample, cond, step, text, ref)
            if self.guidance_weight:
                uncond = self._denoise(sample, cond, step, text * 0, ref)
                out = (1 + self.guidance_weight) * out - self.guidance_weight * uncond
            # AVDC's DDIM re-derives the noise from the clipped x0 prediction; diffusers does that
            # with use_clipped_model_output (its default keeps the unclipped noise)
            sample = self._sampler.step(out, t, sample, generator=generator, use_clipped_model_output=True).prev_sample
        frames = (sample + base).clamp(-1, 1).add(1).mul(127.5).round().to(torch.uint8)
        return frames.reshape(b, n, 3, *self.image_size).to(pixels.device)

    # -- AVDC's released weights ------------------------------------------------------------------
    @classmethod
    def from_avdc_checkpoint(
        cls, path: str | Path, *, text_encoder: TextEncoder | None = None, preset: str | AVDCUnetConfig = "avdc", **kwargs
    ) -> "AVDCVideoModel":
        """Loads the EMA weights of an AVDC Meta-World checkpoint (``model-24.pt``) into the ``avdc`` preset.

        The file is AVDC's trainer checkpoint (``step``, ``model``, ``opt``, ``ema``, ...); its
        ``ema`` entry is an ``ema_pytorch`` state whose ``ema_model.model.unet.*`` weights are those
        of ``UnetMW`` (``preset`` only changes for tests with smaller networks in the same format).

        AVDC trained on 128x128 centre crops of 320x240 corner-camera renders: feed it frames made
        the same way (``make_metaworld_env(image_size=(240, 320))`` and a centre crop).

        Raises:
            FileNotFoundError: no file at ``path``.
            ValueError: the file is not an AVDC checkpoint (unreadable, no EMA weights, or names or
                shapes that do not match ``UnetMW``).
        """
        file = Path(path)
        if not file.is_file():
            raise FileNotFoundError(f"no AVDC checkpoint at {file}")
        try:
            ckpt = torch.load(file, map_location="cpu", weights_only=True)
        except Exception as err:  # noqa: BLE001 - any unreadable file gets the same message
            raise ValueError(f"{file} is not a readable checkpoint ({type(err).__name__}: {err})") from err
        if not isinstance(ckpt, dict) or "ema" not in ckpt:
            raise ValueError(f"{file} has no 'ema' entry: not an AVDC trainer checkpoint (keys: {sorted(ckpt) if isinstance(ckpt, dict) else type(ckpt)})")
        state = {k[len(_EMA_PREFIX):]: v for k, v in ckpt["ema"].items() if k.startswith(_EMA_PREFIX) and k[len(_EMA_PREFIX):].startswith("unet.")}
        model = cls(preset, text_encoder=text_encoder, **{"image_size": 128, **kwargs})
        expected = model.net.state_dict()
        missing = sorted(set(expected) - set(state))
        if missing:
            raise ValueError(f"{file} lacks {len(missing)} UnetMW weights under '{_EMA_PREFIX}' (first: {missing[:3]})")
        bad = [k for k in expected if tuple(state[k].shape) != tuple(expected[k].shape)]
        if bad:
            raise ValueError(f"{file}: weights with unexpected shapes, e.g. {bad[0]} {tuple(state[bad[0]].shape)} != {tuple(expected[bad[0]].shape)}")
        model.net.load_state_dict(state)
        logger.info("loaded AVDC EMA weights from %s (step %s)", file, ckpt.get("step"))
        return model
