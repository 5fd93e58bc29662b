"""The consensus of several sampled plans: draw ``samples`` plans per start frame and keep the medoid.

A diffusion video model trained for an hour on a CPU samples plans that mostly follow the task but now and
then invent a layout, skip ahead or smear the arm. Such errors differ from one draw to the next, while what
the model has learnt is in every draw. Among ``K`` plans from the same start frame, the medoid (the plan with
the smallest summed pixel distance to the others) is the most typical one: a real plan, not an average of
plans (an average would blur the arm into several places), chosen without any reward or critic::

    start frame --repeat K--> model.generate --> K plans --pairwise L2--> the plan closest to the others

It costs ``K`` plans per plan; a plan is made once per video-guided episode and per evaluation episode, so this
is a small share of a run. Written by hand: diffusers and TorchRL pick no sample among several.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from torchrl_vg.video_model import VideoModel


def medoid(candidates: torch.Tensor) -> torch.Tensor:
    """The index ``[B]`` of the medoid of each row's ``K`` candidates ``[B, K, ...]`` (the one whose summed Euclidean
    distance to the others is smallest; ties go to the first).

    Examples:
        >>> import torch
        >>> plans = torch.tensor([[[0.0], [1.0], [1.1], [9.0]]])  # one start frame, four 1-number "plans"
        >>> medoid(plans).tolist()
        [1]
    """
    flat = candidates.flatten(2).float()
    return torch.cdist(flat, flat).sum(-1).argmin(-1)


class ConsensusVideoModel(VideoModel):
    """Plans with ``model`` ``samples`` times per start frame and returns, for each, the medoid plan (see the module).

    Args:
        model: any video model that samples (a diffusion model; a deterministic one gives ``samples`` equal plans).

    Keyword Args:
        samples: plans drawn per start frame (``K`` >= 3: of two, neither is more typical), in one batched ``generate``
            call (``K`` times the batch: mind a GPU's memory with large batches).

    Examples:
        >>> import torch
        >>> from torchrl_vg.video import AVDCVideoModel
        >>> inner = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=lambda t: torch.ones(len(t), 1, 384), num_inference_steps=2)
        >>> model = ConsensusVideoModel(inner, samples=3)
        >>> model.generate(torch.zeros(2, 3, 8, 8, dtype=torch.uint8), ["open the door"] * 2).shape
        torch.Size([2, 2, 3, 8, 8])
    """

    def __init__(self, model: VideoModel, *, samples: int) -> None:
        if not (isinstance(samples, int) and samples >= 3):  # of two plans, each is as far from the other: no medoid
            raise ValueError(f"samples={samples!r} must be an int >= 3 (plans drawn per start frame to take their medoid; "
                             "of 2, neither is more typical)")
        self.model, self.samples = model, samples
        self.num_frames = model.num_frames
        self.image_size = getattr(model, "image_size", None)
        self.condition_keys = getattr(model, "condition_keys", ())

    def generate(self, pixels: torch.Tensor, tasks: Sequence[str], *, num_frames: int | None = None,
                 generator: torch.Generator | None = None, **conditions) -> torch.Tensor:
        self.check_inputs(pixels, tasks)
        k, batch = self.samples, pixels.shape[0]
        rows = torch.arange(batch).repeat_interleave(k)  # each start frame's conditions (its sim state), once per draw
        repeated = {}
        for name, value in conditions.items():
            if isinstance(value, torch.Tensor):
                repeated[name] = value[rows]
            elif isinstance(value, (list, tuple)) and len(value) == batch:
                repeated[name] = type(value)(value[i] for i in rows.tolist())
            else:
                raise TypeError(f"ConsensusVideoModel repeats each start frame's {name!r} per draw: give a tensor (or a list) of "
                                f"{batch} rows, not {type(value).__name__}")
        plans = self.model.generate(pixels.repeat_interleave(k, 0), [t for t in tasks for _ in range(k)], num_frames=num_frames,
                                    generator=generator, **repeated)
        plans = plans.view(batch, k, *plans.shape[1:])
        return plans[torch.arange(batch), medoid(plans)]

    def __repr__(self) -> str:
        return f"ConsensusVideoModel({self.model!r}, samples={self.samples})"
