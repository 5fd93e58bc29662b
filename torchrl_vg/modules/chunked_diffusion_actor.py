"""The goal-conditioned chunked diffusion policy pi(a_{t:t+h} | x_t, x_goal) of the paper.

Horizon convention (written once, used everywhere)::

    observation x_t ──┐                      the policy predicts h actions at once
    goal x_goal ──────┤──> a_t a_{t+1} ... a_{t+n-1} | a_{t+n} ... a_{t+h-1}
                      │    └──── executed (n) ─────┘   └──── discarded ────┘
                      └─ then the actor is called again on x_{t+n} (receding horizon)

    h = ``horizon`` (16 in the paper), n = ``n_action_steps`` (8). During training the target chunk
    is a_t .. a_{t+h-1} of a replay slice whose goal is x_{t+h} (hindsight relabelling).

The split follows Diffusion Policy: :class:`~torchrl_vg.modules.ConditionalUnet1D` is the pure noise
network, this module normalises actions, encodes images and samples with diffusers' schedulers, and
TorchRL's ``MultiStepActorWrapper`` (see :meth:`ChunkedDiffusionActor.as_multistep`) executes the
chunks in envs with the chunk cache in the tensordict.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, TensorSpec
from torchrl.modules.tensordict_module.actors import MultiStepActorWrapper

from torchrl_vg import keys
from torchrl_vg.image_size import as_image_size
from torchrl_vg.modules.action_normalizer import ActionNormalizer, action_bounds
from torchrl_vg.modules.actor_keys import actor_keys
from torchrl_vg.modules.conditional_unet1d import ConditionalUnet1D
from torchrl_vg.modules.image_encoder import ImageEncoder


@dataclass(frozen=True)
class PolicyPreset:
    """Network sizes of the chunked diffusion actor (``preset=`` takes one, or a name of :data:`PRESETS`).

    Examples:
        >>> import dataclasses
        >>> from torchrl.data import Bounded
        >>> tiny = dataclasses.replace(PRESETS["small"], down_dims=(32, 64), feature_dim=16)
        >>> actor = ChunkedDiffusionActor(Bounded(-1.0, 1.0, shape=(4,)), image_size=32, preset=tiny)
        >>> actor.preset.down_dims
        (32, 64)
    """

    encoder: str
    feature_dim: int
    num_keypoints: int
    down_dims: tuple[int, ...]
    kernel_size: int
    step_embed_dim: int
    n_groups: int
    small_channels: tuple[int, ...] = field(default=(16, 32, 64, 128))


PRESETS: dict[str, PolicyPreset] = {
    # The release: two GroupNorm ResNet18 encoders, 32 keypoints, UNet 256/512/1024, kernel 5.
    "paper": PolicyPreset("resnet18", 64, 32, (256, 512, 1024), 5, 128, 8),
    # CPU: narrow trunks and a two-level UNet, sized on 2 cores at 64x64 for a train step of batch
    # 64 under 0.25 s (measured ~0.17 s) and DDIM-8 at batch 1 under 30 ms (~21 ms).
    "small": PolicyPreset("small", 64, 16, (96, 192), 5, 64, 8, (16, 32, 64, 64)),
}

#: diffusers' ``timestep_spacing`` choices for the actor's sampler (``ChunkedDiffusionActor(timestep_spacing=...)``)
TIMESTEP_SPACINGS = ("leading", "trailing", "linspace")


class ChunkExecutor(MultiStepActorWrapper):
    """TorchRL's ``MultiStepActorWrapper`` that also takes unbatched tensordicts (a single env).

    The wrapper selects the envs to replan with a boolean mask over the batch; on a 0-dim
    tensordict that mask adds a batch dim to the new chunk, which the wrapper then rejects. Here an
    unbatched input is given a batch of one for the call and the results are written back.
    """

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.ndim > 0:
            return super().forward(tensordict)
        out = super().forward(tensordict.unsqueeze(0).contiguous())
        tensordict.update(out.squeeze(0))
        return tensordict


class ChunkedDiffusionActor(TensorDictModuleBase):
    """Goal-conditioned diffusion actor: ``"pixels"`` and ``"goal_pixels"`` in, ``"action_chunk"`` out.

    Args:
        action_spec: the env's bounded action spec; actions are normalised to [-1, 1] inside from
            its bounds and returned in env units.

    Keyword Args:
        image_size: ``H`` or ``(H, W)`` of the images.
        horizon: ``h``, actions predicted per call (16).
        n_action_steps: actions executed per call before replanning (8), see :meth:`as_multistep`.
        preset: ``"paper"`` (the release's sizes) or ``"small"`` (CPU).
        num_train_timesteps: DDPM steps (100, squaredcos_cap_v2 betas, epsilon prediction).
        num_inference_steps: denoising steps when sampling (8 with DDIM in the release); also a
            :meth:`sample_chunk` option.
        scheduler: ``"ddim"`` or ``"ddpm"`` for sampling.
        timestep_spacing: where the sampler's steps fall among the training steps (diffusers'
            ``timestep_spacing``): ``"trailing"`` (default: DDIM-8 of 100 evaluates t = 99, 87, 74,
            61, 49, 37, 24, 11, from the last training step, where a sample is pure noise; Lin et al.
            2024, "Common Diffusion Noise Schedules and Sample Steps are Flawed"), ``"leading"``
            (diffusers' default, which Diffusion Policy's DDIM config gets: t = 84, 72, ..., 0, started
            from pure noise all the same) or ``"linspace"``. diffusers' DDIM steps each t to
            t - 100 // 8 = t - 12, so with trailing some steps land one training step off the next
            evaluated t (87 -> 75, not 74): a small mismatch; a step count dividing 100 has none.
            On door-open (small preset, the same two final policies, 25 layouts each) trailing scored
            48 % with the oracle's plans against leading's 20 %, and 46 % against 36 % with the
            trained model's plans (docs/grounding.md). Sampling only: a trained actor can be scored
            either way.
        goal_conditioned: ``False`` drops the goal encoder: the policy sees the observation only
            (the DP BC baseline; ``"goal_pixels"`` is then neither read nor needed).
        goal_size: ``None`` (the paper) or a side ``S``: the goal encoder sees the goal averaged down to
            ``S x S`` (area resampling), a pathway blind to the high-frequency error (grain, a few
            pixels of blur) of generated goal frames; the observation keeps ``image_size``.
        seed: seeds the sampling noise of :meth:`forward` (``None``: torch's global generator).
        in_keys: the observation and goal images read by :meth:`forward` (default
            ``["pixels", "goal_pixels"]``; the observation alone when not ``goal_conditioned``).
        out_keys: where the sampled chunk is written (default ``["action_chunk"]``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> actor = ChunkedDiffusionActor(Bounded(-1.0, 1.0, shape=(4,)), image_size=32, preset="small")
        >>> td = TensorDict({"pixels": torch.zeros(2, 3, 32, 32, dtype=torch.uint8),
        ...                  "goal_pixels": torch.zeros(2, 3, 32, 32, dtype=torch.uint8)}, [2])
        >>> actor(td)["action_chunk"].shape
        torch.Size([2, 16, 4])
        >>> actor._sampler.set_timesteps(8); actor._sampler.timesteps.tolist()[:2]  # trailing: from t = 99
        [99, 87]
        >>> leading = ChunkedDiffusionActor(Bounded(-1.0, 1.0, shape=(4,)), image_size=32, preset="small", timestep_spacing="leading")
        >>> leading._sampler.set_timesteps(8); leading._sampler.timesteps.tolist()[:2]
        [84, 72]
    """

    def __init__(
        self,
        action_spec: TensorSpec,
        *,
        image_size: int | Sequence[int],
        horizon: int = 16,
        n_action_steps: int = 8,
        preset: str | PolicyPreset = "paper",
        num_train_timesteps: int = 100,
        num_inference_steps: int = 8,
        scheduler: str = "ddim",
        timestep_spacing: str = "trailing",
        goal_conditioned: bool = True,
        goal_size: int | None = None,
        seed: int | None = None,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__()
        self.in_keys, self.out_keys = actor_keys(in_keys, out_keys, goal_conditioned, [keys.ACTION_CHUNK])
        if not isinstance(action_spec, Bounded):
            raise TypeError(f"the action spec must be Bounded (got {type(action_spec).__name__}): actions are normalised by its bounds")
        low, high = action_bounds(action_spec)
        if not (torch.isfinite(low).all() and torch.isfinite(high).all() and (high > low).all()):
            raise ValueError(f"the action spec bounds low={low.tolist()} high={high.tolist()} must be finite with high > low")
        if isinstance(preset, str):
            if preset not in PRESETS:
                raise ValueError(f"preset={preset!r} is unknown; use one of {sorted(PRESETS)} or a PolicyPreset")
            preset = PRESETS[preset]
        self.image_size = as_image_size(image_size)
        self.preset = preset
        factor = 2 ** (len(preset.down_dims) - 1)
        if not (isinstance(horizon, int) and horizon >= factor and horizon % factor == 0):
            raise ValueError(
                f"horizon={horizon!r} must be a positive multiple of {factor}: the UNet halves the chunk "
                f"{len(preset.down_dims) - 1} times (down_dims={preset.down_dims})"
            )
        if not (isinstance(n_action_steps, int) and 1 <= n_action_steps <= horizon):
            raise ValueError(f"n_action_steps={n_action_steps!r} must be in [1, horizon={horizon}]")
        if scheduler not in ("ddim", "ddpm"):
            raise ValueError(f"scheduler={scheduler!r} must be 'ddim' or 'ddpm'")
        if timestep_spacing not in TIMESTEP_SPACINGS:
            raise ValueError(f"timestep_spacing={timestep_spacing!r} is not a DDIM spacing: use one of {TIMESTEP_SPACINGS} "
                             "(policy.timestep_spacing=trailing in a config)")
        self.horizon, self.n_action_steps, self.action_dim = horizon, n_action_steps, low.numel()
        self.action_norm = ActionNormalizer(low, high)

        encoders = [
            ImageEncoder(preset.encoder, num_keypoints=preset.num_keypoints, feature_dim=preset.feature_dim, small_channels=preset.small_channels)
            for _ in range(2 if goal_conditioned else 1)
        ]
        self.goal_conditioned = goal_conditioned
        self.obs_encoder = encoders[0]
        self.goal_encoder = encoders[1] if goal_conditioned else None
        min_size = self.obs_encoder.min_size
        if min(self.image_size) < min_size:
            raise ValueError(f"image_size={self.image_size} is too small for the {preset.encoder!r} encoder: each side must be >= {min_size}")
        if goal_size is not None and not (isinstance(goal_size, int) and min_size <= goal_size <= min(self.image_size)):
            raise ValueError(f"goal_size={goal_size!r} must be null or an int in [{min_size}, {min(self.image_size)}] "
                             f"(the {preset.encoder!r} encoder's smallest input, the image size)")
        self.goal_size = None if goal_size is None or (goal_size, goal_size) == self.image_size else goal_size
        self.unet = ConditionalUnet1D(
            self.action_dim,
            len(encoders) * preset.feature_dim,
            down_dims=preset.down_dims,
            kernel_size=preset.kernel_size,
            step_embed_dim=preset.step_embed_dim,
            n_groups=preset.n_groups,
        )
        self.noise_scheduler = DDPMScheduler(
            num_train_timesteps=num_train_timesteps,
            beta_schedule="squaredcos_cap_v2",
            clip_sample=True,
            prediction_type="epsilon",
        )
        self.scheduler_kind = scheduler
        self.num_inference_steps = self._check_steps(num_inference_steps)
        self._sampler = (DDIMScheduler if scheduler == "ddim" else DDPMScheduler).from_config(
            self.noise_scheduler.config, timestep_spacing=timestep_spacing)
        self.generator = None
        if seed is not None:
            self.generator = torch.Generator().manual_seed(seed)

    # -- pieces the loss uses -------------------------------------------------------------------
    @property
    def num_train_timesteps(self) -> int:
        return self.noise_scheduler.config.num_train_timesteps

    @property
    def timestep_spacing(self) -> str:
        """The sampler's DDIM spacing (read-only: the sampler's own config holds it).

        Example:
            >>> from torchrl.data import Bounded
            >>> ChunkedDiffusionActor(Bounded(-1.0, 1.0, shape=(4,)), image_size=32, preset="small").timestep_spacing
            'trailing'
        """
        return self._sampler.config.timestep_spacing

    def _check_steps(self, steps: int) -> int:
        if not (isinstance(steps, int) and 1 <= steps <= self.num_train_timesteps):
            raise ValueError(f"num_inference_steps={steps!r} must be an int in [1, num_train_timesteps={self.num_train_timesteps}]")
        return steps

    def normalize(self, action: torch.Tensor) -> torch.Tensor:
        """Env units -> [-1, 1] by the action spec's bounds."""
        return self.action_norm.normalize(action)

    def denormalize(self, action: torch.Tensor) -> torch.Tensor:
        """[-1, 1] -> env units (clamped to the bounds, so actions always lie in the spec)."""
        return self.action_norm.denormalize(action)

    def _check_images(self, pixels: torch.Tensor, name: str) -> None:
        if pixels.dtype != torch.uint8 or pixels.ndim < 3 or pixels.shape[-3] != 3:
            raise ValueError(f"{name} must be uint8 [..., 3, H, W], got {pixels.dtype} {tuple(pixels.shape)}")
        if tuple(pixels.shape[-2:]) != self.image_size:
            raise ValueError(
                f"{name} of size {tuple(pixels.shape[-2:])} do not match the actor's image_size={self.image_size}; "
                "render the env at that size"
            )

    def condition(self, pixels: torch.Tensor, goal_pixels: torch.Tensor | None = None) -> torch.Tensor:
        """The FiLM condition ``[B, 2 * feature_dim]`` from uint8 observation and goal images
        (``[B, feature_dim]`` from the observation alone when not ``goal_conditioned``)."""
        self._check_images(pixels, keys.PIXELS)
        if not self.goal_conditioned:
            return self.obs_encoder(pixels)
        if goal_pixels is None:
            raise ValueError("this actor is goal-conditioned: it needs goal_pixels (or build it with goal_conditioned=False)")
        self._check_images(goal_pixels, keys.GOAL_PIXELS)
        if self.goal_size is not None:  # float from here: the encoder scales any dtype the same way
            goal_pixels = F.interpolate(goal_pixels.float(), size=(self.goal_size, self.goal_size), mode="area")
        return torch.cat([self.obs_encoder(pixels), self.goal_encoder(goal_pixels)], dim=-1)

    def predict_noise(self, noisy_chunk: torch.Tensor, timestep: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """epsilon(noisy normalised chunk ``[B, h, A]``, step ``[B]``, condition)."""
        return self.unet(noisy_chunk, timestep, cond)

    # -- sampling -------------------------------------------------------------------------------
    @torch.no_grad()
    def sample_chunk(
        self,
        pixels: torch.Tensor,
        goal_pixels: torch.Tensor | None = None,
        *,
        num_inference_steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Samples action chunks ``[B, h, A]`` in env units for uint8 images ``[B, 3, H, W]``."""
        steps = self.num_inference_steps if num_inference_steps is None else self._check_steps(num_inference_steps)
        generator = self.generator if generator is None else generator
        cond = self.condition(pixels, goal_pixels)
        sample = torch.randn(cond.shape[0], self.horizon, self.action_dim, generator=generator).to(cond.device)
        self._sampler.set_timesteps(steps, device=cond.device)
        for t in self._sampler.timesteps:
            eps = self.predict_noise(sample, t.expand(cond.shape[0]).to(cond.device), cond)
            sample = self._sampler.step(eps, t, sample, generator=generator).prev_sample
        return self.denormalize(sample)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pixels = tensordict.get(self.in_keys[0])
        batch, device = pixels.shape[:-3], next(self.parameters()).device  # envs on CPU, actor anywhere
        goal = tensordict.get(self.in_keys[1]) if self.goal_conditioned else None
        goal = None if goal is None else goal.reshape(-1, *goal.shape[-3:]).to(device)
        chunk = self.sample_chunk(pixels.reshape(-1, *pixels.shape[-3:]).to(device), goal)
        tensordict.set(self.out_keys[0], chunk.reshape(*batch, self.horizon, self.action_dim).to(pixels.device))
        return tensordict

    def as_multistep(self) -> ChunkExecutor:
        """This actor under TorchRL's ``MultiStepActorWrapper``: each env executes ``n_action_steps``
        actions of a chunk, then the actor replans; the chunk cache lives in the tensordict and an
        env's ``is_init`` (``InitTracker``) restarts its chunk without touching the others."""
        return ChunkExecutor(
            self,
            n_steps=self.horizon,
            action_keys=[keys.ACTION],
            chunk_keys=[self.out_keys[0]],
            init_key=keys.IS_INIT,
            replan_interval=self.n_action_steps,
        )

    def extra_repr(self) -> str:
        params = sum(p.numel() for p in self.parameters())
        return (
            f"image_size={self.image_size}, horizon={self.horizon}, n_action_steps={self.n_action_steps}, "
            f"scheduler={self.scheduler_kind}, num_inference_steps={self.num_inference_steps}, "
            f"timestep_spacing={self.timestep_spacing}, goal_size={self.goal_size}, params={params / 1e6:.1f}M"
        )
