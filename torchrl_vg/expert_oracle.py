"""The oracle video models of the benchmarks with a scripted expert (the kitchen's, LIBERO's): what they share.

An expert oracle plays its benchmark's scripted expert in a private copy of the env, started from the episode's exact
simulator state (``"sim_state"``), and returns ``num_frames`` of the frames it rendered, spaced evenly to the last one
(the success frame when the expert succeeds). A benchmark writes only :meth:`ExpertOracle.rollout`; the inputs'
checks, the spacing, ``last_success`` and pickling without the private sims are here.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

import numpy as np
import torch

from torchrl_vg import keys
from torchrl_vg.video_model import VideoModel


def spaced_frames(frames: Sequence[np.ndarray], n: int) -> torch.Tensor:
    """``n`` of ``frames`` (uint8 ``[3, H, W]`` each), evenly spaced after the first and ending at the last.

    Examples:
        >>> frames = [np.full((3, 1, 1), i, dtype=np.uint8) for i in range(10)]
        >>> spaced_frames(frames, 3)[:, 0, 0, 0].tolist()
        [3, 6, 9]
    """
    last = len(frames) - 1
    return torch.from_numpy(np.stack([frames[round((k + 1) * last / n)] for k in range(n)]))


class ExpertOracle(VideoModel):
    """Base of the oracles that replay a scripted expert from the env's exact state.

    Keyword Args:
        image_size, camera: the env's view (the plans must be its frames).
        num_frames: frames per plan (7, the paper's).
        max_steps: the expert's step limit per plan.

    Subclasses set :attr:`name` and :attr:`env_hint` (for the errors) and write :meth:`rollout`, keeping their private
    envs in ``self._sims`` (dropped when pickled to worker processes; each rebuilds its own).

    Examples:
        >>> class Counting(ExpertOracle):  # a stand-in expert: frames that count the steps, success at step 4
        ...     name, env_hint = "the counting oracle", "give sim_state"
        ...     def rollout(self, text, state, size):
        ...         return [np.full((3, *size), t, dtype=np.uint8) for t in range(1, 5)], True
        >>> oracle = Counting(image_size=2, num_frames=2, max_steps=10)
        >>> plan = oracle.generate(torch.zeros(1, 3, 2, 2, dtype=torch.uint8), ["count"], sim_state=torch.zeros(1, 3))
        >>> plan[0, :, 0, 0, 0].tolist(), oracle.last_success
        ([3, 4], [True])
    """

    condition_keys = (keys.SIM_STATE,)
    #: how errors name the oracle, and the env option that gives the state it plans from
    name, env_hint = "the oracle", "make the env with sim_state=True"

    def __init__(self, *, image_size: int | Sequence[int] = 128, camera=None, num_frames: int = 7, max_steps: int = 120) -> None:
        if not (isinstance(num_frames, int) and num_frames >= 1):
            raise ValueError(f"num_frames={num_frames!r} must be a positive int")
        self.image_size, self.camera, self.num_frames, self.max_steps = image_size, camera, num_frames, max_steps
        self._sims: dict[str, tuple] = {}
        #: whether the expert reached success in each plan of the last call
        self.last_success: list[bool] = []

    def __getstate__(self) -> dict:  # pickled to worker processes without its sims (MuJoCo objects); each rebuilds its own
        return {**self.__dict__, "_sims": {}}

    @abc.abstractmethod
    def rollout(self, text: str, state: np.ndarray, size: tuple[int, int]) -> tuple[list[np.ndarray], bool]:
        """The frames (uint8 ``[3, H, W]``, after each step) of the expert on task ``text`` from the flat sim state
        ``state``, up to its first success or :attr:`max_steps`, and whether it succeeded; ``size`` is the env's
        ``(H, W)``, to be checked against the copy's frames (:meth:`check_size`)."""

    def check_size(self, frame: np.ndarray, size: tuple[int, int]) -> None:
        """A one-line error when the copy renders frames of another size than the env's."""
        if tuple(frame.shape[1:]) != tuple(size):
            raise ValueError(f"{self.name} renders {tuple(frame.shape[1:])} frames but the env gives {tuple(size)}: set image_size to match")

    def generate(self, pixels: torch.Tensor, tasks: Sequence[str], *, num_frames: int | None = None, generator=None,
                 sim_state: torch.Tensor | None = None) -> torch.Tensor:
        self.check_inputs(pixels, tasks)
        if sim_state is None:
            raise ValueError(f"{self.name} needs the env's sim_state: {self.env_hint}")
        if sim_state.shape[0] != len(tasks):
            raise ValueError(f"sim_state has {sim_state.shape[0]} rows for {len(tasks)} tasks: give one state per plan")
        n, plans, self.last_success = num_frames or self.num_frames, [], []
        size = tuple(pixels.shape[-2:])
        for i, text in enumerate(tasks):
            frames, success = self.rollout(text, sim_state[i].detach().cpu().double().numpy(), size)
            plans.append(spaced_frames(frames, n))
            self.last_success.append(success)
        return torch.stack(plans).to(pixels.device)
