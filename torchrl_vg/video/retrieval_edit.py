"""A trained video model that edits the nearest demo's plan instead of sampling from noise.

A diffusion video model trained for an hour or two on a CPU has learned where the arm goes but not
how the scene looks: sampled from noise, its plans are blurred and nearly the same for every layout
(plan error 0.012 on new door-open layouts after 2.6 CPU hours, vs 0.004 for the nearest demo's real
frames). Retrieval has the opposite fault: sharp real frames, but of another layout. This model
takes the retrieved plan (:class:`~torchrl_vg.video.NearestDemoVideoModel`), noises it part of the
way up the diffusion schedule and lets the trained model denoise it from there, conditioned on the
actual start frame and the task (SDEdit, Meng et al. 2022, via ``AVDCVideoModel.generate(init=...,
strength=...)``): the plan keeps the demo's motion and sharpness and moves toward the start
frame's layout. A model trained for this (``AVDCVideoModel(reference_plan=True)``, on leave-one-out
retrieved plans) also sees the retrieved plan at every step and predicts its differences from it;
it is given the plan as ``reference=`` and samples from noise unless told a ``strength``.

Written by hand: a composition of two video models; diffusers' img2img pipelines are for its
image UNets, not for a user's video network, so the truncated DDIM schedule lives in
:meth:`~torchrl_vg.video.AVDCVideoModel.generate`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from torchrl_vg.video.avdc_video_model import AVDCVideoModel, spread_frames
from torchrl_vg.video.nearest_demo import NearestDemoVideoModel
from torchrl_vg.video_model import VideoModel


class RetrievalEditVideoModel(VideoModel):
    """Plans by retrieving the nearest demo's plan and editing it with a diffusion video model.

    Args:
        model: the trained diffusion video model that edits.
        retrieval: the retrieval model whose plans are edited (built on the same kind of demos).

    Keyword Args:
        strength: the fraction of ``model``'s DDIM schedule run from the noised retrieved plan (in
            (0, 1]): small keeps the demo's frames, 1 starts from noise (which ignores them, unless
            the model is a ``reference_plan`` one). Default: 1 for a ``reference_plan`` model, else 0.3.
        num_inference_steps: DDIM steps of the whole schedule (default: ``model``'s); the edit
            runs ``round(num_inference_steps * strength)`` of them (at least one).

    Raises:
        ValueError: the two models' frame sizes differ, or ``strength`` is out of range.

    Examples:
        >>> import torch
        >>> from torchrl_vg.data.demos import ExpertEpisode
        >>> demo = ExpertEpisode(torch.randint(0, 256, (10, 3, 8, 8), dtype=torch.uint8), "t", "open the door")
        >>> model = AVDCVideoModel("tiny", image_size=8, num_frames=3, text_encoder=lambda t: torch.ones(len(t), 1, 384))
        >>> planner = RetrievalEditVideoModel(model, NearestDemoVideoModel([demo], num_frames=3), strength=0.2)
        >>> planner.generate(demo.frames[:1], ["open the door"]).shape
        torch.Size([1, 3, 3, 8, 8])
        >>> planner.last_match
        [(0, 0)]
    """

    def __init__(
        self, model: AVDCVideoModel, retrieval: NearestDemoVideoModel, *, strength: float | None = None, num_inference_steps: int | None = None
    ) -> None:
        if strength is None:
            strength = 1.0 if model.reference_plan else 0.3
        if not 0.0 < float(strength) <= 1.0:
            raise ValueError(f"strength={strength!r} must be in (0, 1]: the fraction of the DDIM steps run from the retrieved plan")
        if tuple(retrieval.image_size) != tuple(model.image_size):
            raise ValueError(
                f"the retrieval demos are {tuple(retrieval.image_size)} pixels but the video model makes {tuple(model.image_size)}: "
                "record the demos at the video model's image_size"
            )
        self.model, self.retrieval = model, retrieval
        self.strength, self.num_inference_steps = float(strength), num_inference_steps
        self.num_frames = model.num_frames

    @property
    def last_match(self) -> list[tuple[int, int]]:
        """The ``(episode index, frame)`` of the demo each plan of the last call was retrieved from."""
        return self.retrieval.last_match

    def generate(
        self,
        pixels: torch.Tensor,
        tasks: Sequence[str],
        *,
        num_frames: int | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """The retrieved plan of each start frame, edited toward its layout by the diffusion model. Fewer frames than
        the model's (a closed-loop replan): a whole plan is retrieved and edited, and keyframes of it up to the task's
        completion are kept (as :meth:`AVDCVideoModel.generate` does)."""
        n = num_frames or self.num_frames
        whole = max(n, self.model.num_frames)
        plan = self.retrieval.generate(pixels, tasks, num_frames=whole)
        edited = self.model.generate(
            pixels, tasks, num_frames=whole, generator=generator, num_inference_steps=self.num_inference_steps,
            init=None if self.strength == 1.0 else plan, strength=self.strength, reference=plan if self.model.reference_plan else None,
        )
        return edited if whole == n else edited[:, spread_frames(whole, n)]
