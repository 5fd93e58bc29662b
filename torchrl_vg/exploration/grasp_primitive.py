"""The release's grasp primitive for video-guided exploration (the paper's Appendix, "Exploration Grasping Primitive").

Random chunks and an untrained policy almost never close the gripper around a mug. The release helps the
exploration with one heuristic: when the end effector is low and the wrist camera sees something close
beneath it, the arm goes straight down a little and closes the gripper; the steps of that grasp go into the
video-guided episode like any other, so the policy learns from them. Read from its LIBERO trainer:

- the probe: the mean metric depth of a band of the wrist camera's 128 x 128 depth image (rows 75-82 % of
  robosuite's bottom-up image, i.e. rows 18-25 % of the upright one; columns 35-65 %), compared with the
  end effector's height: ``|z - depth| > 0.36`` (about 0.35 above the bare table: something at least a few
  cm tall is there) and ``z < 0.56`` (near the table) fires it;
- when: after every policy call (8 actions), in video-guided episodes only, at most once per episode;
- what: 16 steps of ``[0, 0, d, 0, 0, 0, 0]`` with ``d`` drawn once per grasp from the task's range
  (-0.11..-0.10 for mugs, -0.99..-0.98 for the low pudding box), then 8 steps of ``[0, 0, 0, 0, 0, 0, +0.98]``;
- the gripper: held open (-0.98) in every policy action before the grasp, closed (+0.98) after it.

:class:`GraspPrimitive` wraps the acting policy (a ``MultiStepActorWrapper`` such as the diffusion actor's
``as_multistep()``) and writes the executed action, so the buffer stores what the robot did. Its per-env
state lives in the tensordict (``"grasp_state"``), restarted on ``is_init``; after a grasp the wrapped
policy replans from the new observation (its ``is_init`` is raised for that one call). One difference from
the release: the 24 scripted steps count towards the current plan frame's step budget
(:class:`~torchrl_vg.envs.transforms.VideoSubgoalTransform`), where the release adds them on top.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_vg import keys

#: the probe band of the upright wrist depth image: (row start, row end), (column start, column end) as fractions
RELEASE_BAND = ((0.18, 0.25), (0.35, 0.65))
#: the band where our renders show the object under the open fingers (measured with LIBERO's scripted expert at its grasp
#: points: bench/grasp_probe.py); the release's rows see only the table beyond it
CALIBRATED_BAND = ((0.56, 0.75), (0.35, 0.65))
#: the probes (``explore.grasp_probe``): the release's rule as read, and ours calibrated on our renders: something at least
#: 2 cm above the table seen in the band (z_gap) and within reach of the descent (max_depth, the band's mean depth),
#: instead of the release's absolute height (the tall red mug's grasp point is above its 0.56 m). bench/grasp_probe.py,
#: slow descents over the object / the bare table: release 0 / 20 fires (0 lifts), 1 / 20 false; calibrated 20 / 20,
#: 17 / 20 lifts, 0 / 20 false on the 5 tasks x 4 states it was set on; 12 / 12, 11 / 12, 1 / 12 on 3 other tasks x 4 other states
PROBES = {
    "release": {"band": RELEASE_BAND, "z_gap": 0.36, "max_height": 0.56, "max_depth": None},
    "calibrated": {"band": CALIBRATED_BAND, "z_gap": 0.355, "max_height": None, "max_depth": 0.178},
}


class GraspPrimitive(TensorDictModuleBase):
    """Wraps an acting policy with the release's grasp primitive (see the module doc for the rule).

    Args:
        policy: the acting policy; reads its own keys and ``"is_init"``, writes ``"action"``.

    Keyword Args:
        z_gap: fire when ``|eef z - mean band depth|`` exceeds it (metres; the release's 0.36).
        max_height: ... and the end effector is below this world height (the release's 0.56; ``None``: any).
        max_depth: ... and the band's mean depth is below this (metres; ``None``, the release's: any). :data:`PROBES`
            holds the release's rule and ours calibrated on our renders.
        band: the probe band of the upright depth image, fractions ``((row0, row1), (col0, col1))``.
        check_every: policy steps between probes (the policy's executed chunk: 8).
        down_steps, close_steps: the grasp's scripted steps: descend, then close (16 and 8).
        descent: the descent's z-action range when the env gives none (``"grasp_descent"``; the mugs' by default).
        force: the gripper action's magnitude (0.98): ``-force`` open before the grasp, ``+force`` closed from it on.
        gripper_dim: the gripper's action dim.

    The descent is drawn from torch's global generator (a collector seeds it per episode).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> still = TensorDictModule(lambda px: torch.zeros(*px.shape[:-3], 7), in_keys=["pixels"], out_keys=["action"])
        >>> grasp = GraspPrimitive(still, check_every=2, down_steps=2, close_steps=1, descent=(-0.1, -0.1))
        >>> td = TensorDict({"pixels": torch.zeros(3, 8, 8, dtype=torch.uint8), "is_init": torch.ones(1, dtype=torch.bool),
        ...                  "eef_pos": torch.tensor([0.0, 0.0, 0.5]), "wrist_depth": torch.full((16, 16), 0.05)}, [])
        >>> actions = []
        >>> for _ in range(6):  # an object 5 cm under a gripper 0.5 m up: the probe after 2 policy steps fires
        ...     actions.append(grasp(td)["action"][[2, 6]].tolist())
        ...     td["is_init"] = torch.zeros(1, dtype=torch.bool)
        >>> [[round(z, 2), round(g, 2)] for z, g in actions]
        [[0.0, -0.98], [0.0, -0.98], [-0.1, 0.0], [-0.1, 0.0], [0.0, 0.98], [0.0, 0.98]]
        >>> grasp.grasps
        1
    """

    def __init__(
        self,
        policy: TensorDictModuleBase,
        *,
        z_gap: float = 0.36,
        max_height: float | None = 0.56,
        max_depth: float | None = None,
        band: Sequence[Sequence[float]] = RELEASE_BAND,
        check_every: int = 8,
        down_steps: int = 16,
        close_steps: int = 8,
        descent: Sequence[float] = (-0.11, -0.10),
        force: float = 0.98,
        gripper_dim: int = -1,
    ) -> None:
        super().__init__()
        for name, value in (("check_every", check_every), ("down_steps", down_steps), ("close_steps", close_steps)):
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name}={value!r} must be a positive int")
        (r0, r1), (c0, c1) = band
        if not (0 <= r0 < r1 <= 1 and 0 <= c0 < c1 <= 1):
            raise ValueError(f"band={band!r} must be ((row0, row1), (col0, col1)) with 0 <= start < end <= 1 (fractions of the image)")
        if len(descent) != 2 or descent[0] > descent[1]:
            raise ValueError(f"descent={descent!r} must be a range (low, high) with low <= high")
        self.policy = policy
        self.z_gap, self.band = float(z_gap), ((r0, r1), (c0, c1))
        self.max_height = None if max_height is None else float(max_height)
        self.max_depth = None if max_depth is None else float(max_depth)
        self.check_every, self.down_steps, self.close_steps = check_every, down_steps, close_steps
        self.descent, self.force, self.gripper_dim = (float(descent[0]), float(descent[1])), float(force), gripper_dim
        #: grasps fired since this wrapper was built (all envs, all episodes)
        self.grasps = 0
        self.in_keys = [*policy.in_keys, *(k for k in (keys.IS_INIT, keys.WRIST_DEPTH, keys.EEF_POS) if k not in policy.in_keys)]
        self.out_keys = [*policy.out_keys, *(k for k in (keys.ACTION, keys.GRASP_STATE) if k not in policy.out_keys)]

    def probe(self, depth: torch.Tensor, eef_pos: torch.Tensor) -> torch.Tensor:
        """Whether something graspable is under the gripper: bool ``[n]`` from depth ``[n, H, W]`` and positions ``[n, 3]``.

        Examples:
            >>> import torch
            >>> from tensordict.nn import TensorDictModule
            >>> grasp = GraspPrimitive(TensorDictModule(torch.nn.Identity(), in_keys=["pixels"], out_keys=["action"]))
            >>> table, mug = torch.full((1, 128, 128), 0.20), torch.full((1, 128, 128), 0.10)
            >>> z = torch.tensor([[0.0, 0.0, 0.55]])  # 0.35 above the table's depth: bare table
            >>> grasp.probe(table, z).item(), grasp.probe(mug, z).item(), grasp.probe(mug, z + 0.1).item()
            (False, True, False)
        """
        (r0, r1), (c0, c1) = self.band
        h, w = depth.shape[-2:]
        rows, cols = slice(round(h * r0), max(round(h * r1), round(h * r0) + 1)), slice(round(w * c0), max(round(w * c1), round(w * c0) + 1))
        mean = depth[:, rows, cols].mean((-1, -2))
        z = eef_pos[:, 2]
        fire = (z - mean).abs() > self.z_gap
        if self.max_height is not None:
            fire = fire & (z < self.max_height)
        if self.max_depth is not None:
            fire = fire & (mean < self.max_depth)
        return fire

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch, n = tensordict.batch_size, max(1, tensordict.batch_size.numel())
        for key in (keys.WRIST_DEPTH, keys.EEF_POS):
            if key not in tensordict.keys():
                raise KeyError(f"GraspPrimitive reads {key!r}: make the env with make_libero_env(..., grasp_probe=True)")
        is_init = tensordict.get(keys.IS_INIT)
        init = is_init.reshape(n)
        state = tensordict.get(keys.GRASP_STATE, None)
        fresh = torch.tensor([-1.0, 0.0, 0.0]).expand(n, 3)
        state = fresh.clone() if state is None else torch.where(init[:, None], fresh, state.reshape(n, 3).float())
        phase, calls, descent = state.unbind(-1)
        scripted_len = self.down_steps + self.close_steps
        depth = tensordict.get(keys.WRIST_DEPTH).float()
        fire = (phase < 0) & (calls > 0) & (calls % self.check_every == 0)
        if fire.any():
            fire = fire & self.probe(depth.reshape(n, *depth.shape[-2:]), tensordict.get(keys.EEF_POS).reshape(n, 3).float())
        if fire.any():
            given = tensordict.get(keys.GRASP_DESCENT, None)
            low, high = (given.reshape(n, 2).float().unbind(-1) if given is not None
                         else (torch.full((n,), self.descent[0]), torch.full((n,), self.descent[1])))
            descent = torch.where(fire, low + torch.rand(n) * (high - low), descent)
            phase = torch.where(fire, torch.zeros_like(phase), phase)
            self.grasps += int(fire.sum())
        scripted, resume = (phase >= 0) & (phase < scripted_len), phase == scripted_len
        # the wrapped policy acts every step (its chunk cache stays in step); after a grasp it replans from the new view
        if resume.any():
            tensordict.set(keys.IS_INIT, (init | resume).reshape(is_init.shape))
        tensordict = self.policy(tensordict)
        tensordict.set(keys.IS_INIT, is_init)
        action = tensordict.get(keys.ACTION)
        flat = action.reshape(n, -1).clone()
        g = self.gripper_dim
        down, close = scripted & (phase < self.down_steps), scripted & (phase >= self.down_steps)
        flat[scripted] = 0.0
        flat[:, 2] = torch.where(down, descent.to(flat.dtype), flat[:, 2])
        flat[:, g] = torch.where(phase < 0, -self.force, torch.where(down, 0.0, flat[:, g]))
        flat[:, g] = torch.where(close | (phase >= scripted_len), self.force, flat[:, g])
        tensordict.set(keys.ACTION, flat.reshape(action.shape))
        calls = torch.where(phase < 0, calls + 1, calls)
        phase = torch.where(scripted, phase + 1, torch.where(resume, phase + 1, phase))
        tensordict.set(keys.GRASP_STATE, torch.stack([phase, calls, descent], -1).reshape(*batch, 3))
        return tensordict
