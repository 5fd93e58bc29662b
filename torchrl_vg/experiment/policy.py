"""The policy of a run or a baseline, built once: the network trained, its loss, its EMA and the policy acting in envs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Categorical, OneHot, TensorSpec
from torchrl.objectives.common import LossModule

from torchrl_vg.modules import PRESETS, ChunkedDiffusionActor, GoalAugmentation, GoalConditionedMLPActor, PolicyEMA
from torchrl_vg.modules.goal_augmentation import parse_goal_augment
from torchrl_vg.objectives import ChunkedDiffusionLoss, GoalConditionedBCLoss

#: the policy kinds: the goal-conditioned chunked diffusion policy, or a single-action MLP
POLICY_KINDS = ("diffusion", "mlp")


@dataclass(frozen=True)
class MLPPreset:
    """Sizes of the single-action :class:`~torchrl_vg.modules.GoalConditionedMLPActor` (``policy.kind=mlp``).

    Examples:
        >>> MLP_PRESETS["nav"]
        MLPPreset(encoder='resnet18', feature_dim=1024, hidden_dims=(256, 128))
    """

    encoder: str
    feature_dim: int = 256
    hidden_dims: tuple[int, ...] = (256, 256)


#: ``policy.preset`` of ``kind=mlp``: ``paper`` and ``small`` are the single-action ablation and the GCBC/BC baselines'
#: sizes; ``nav`` is the paper's navigation policy (its iTHOR table: ResNet18, a 3-layer ReLU MLP
#: ``[(1024, 256), (256, 128), (128, 4)]``, the 1024 being the image features), ``nav_small`` the same MLP on the CPU encoder.
MLP_PRESETS: dict[str, MLPPreset] = {
    "paper": MLPPreset("resnet18"),
    "small": MLPPreset("small"),
    "nav": MLPPreset("resnet18", 1024, (256, 128)),
    "nav_small": MLPPreset("small", 1024, (256, 128)),
}


@dataclass
class Policy:
    """A policy's pieces: ``actor`` (the network trained), its ``loss``, its ``ema`` and ``env_policy`` (the EMA
    weights acting in envs: 8 actions of each 16-action chunk for the diffusion actor).

    Examples:
        >>> from torchrl.data import Bounded
        >>> p = make_policy(Bounded(-1.0, 1.0, shape=(4,)), kind="mlp", image_size=16)
        >>> type(p.actor).__name__, type(p.loss).__name__, p.env_policy is p.ema.module
        ('GoalConditionedMLPActor', 'GoalConditionedBCLoss', True)
    """

    actor: nn.Module
    loss: LossModule
    ema: PolicyEMA
    env_policy: TensorDictModuleBase


def make_policy(
    action_spec: TensorSpec,
    *,
    image_size: int | Sequence[int],
    kind: str = "diffusion",
    preset: str = "small",
    horizon: int = 16,
    n_action_steps: int = 8,
    num_inference_steps: int = 8,
    timestep_spacing: str = "trailing",
    goal_size: int | None = None,
    goal_augment: str | None = "none",
    goal_augment_p: float = 0.5,
    goal_conditioned: bool = True,
    task_features: torch.Tensor | None = None,
    device: torch.device | str = "cpu",
) -> Policy:
    """Builds a policy: its keywords are the ``policy`` section of the configs (``make_policy(spec, image_size=64,
    **cfg["policy"])``).

    Args:
        action_spec: the env's action spec: bounded, or (``kind="mlp"``) ``Categorical``/``OneHot`` for discrete actions.

    Keyword Args:
        image_size: the env's image size.
        kind: ``"diffusion"`` (:class:`~torchrl_vg.modules.ChunkedDiffusionActor` with
            :class:`~torchrl_vg.objectives.ChunkedDiffusionLoss`) or ``"mlp"`` (the single-action
            :class:`~torchrl_vg.modules.GoalConditionedMLPActor` with its BC loss).
        preset: ``"paper"`` (ResNet18 encoders, the paper's sizes) or ``"small"`` (a CPU); ``kind="mlp"`` also takes
            ``"nav"`` (the paper's navigation policy: ResNet18 + MLP 1024-256-128-n) and ``"nav_small"`` (see :data:`MLP_PRESETS`).
        horizon, n_action_steps, num_inference_steps: the diffusion actor's chunk (predicted, executed) and DDIM steps.
        timestep_spacing: where the diffusion actor's DDIM steps fall (``"trailing"``: from pure noise, t=99;
            ``"leading"``: diffusers' default, t=84; ``"linspace"``); see :class:`~torchrl_vg.modules.ChunkedDiffusionActor`.
            The single-action ``kind="mlp"`` actor has no sampler and does not read it.
        goal_size: the diffusion actor's goal encoder sees the goal averaged down to this size (``None``: the paper).
        goal_augment, goal_augment_p: training goals corrupted by :class:`~torchrl_vg.modules.GoalAugmentation`
            (``"shift+blur+noise"``, ...; ``"none"``: the paper) with this probability.
        goal_conditioned: ``False`` for the baselines without goals (BC, DP BC).
        task_features: ``kind="mlp"`` only: ``[n_tasks, text_dim]`` task-text features the actor concatenates to its
            image features by ``"task_id"`` (the multi-task BC baseline; see :class:`~torchrl_vg.modules.GoalConditionedMLPActor`).
        device: where the networks live.

    Examples:
        >>> from torchrl.data import Bounded
        >>> p = make_policy(Bounded(-1.0, 1.0, shape=(4,)), image_size=32, goal_size=16, goal_augment="shift+noise")
        >>> type(p.actor).__name__, type(p.env_policy).__name__, p.actor.n_action_steps, p.actor.timestep_spacing
        ('ChunkedDiffusionActor', 'ChunkExecutor', 8, 'trailing')
        >>> from torchrl.data import Categorical
        >>> nav = make_policy(Categorical(4), kind="mlp", preset="nav_small", image_size=32)
        >>> nav.actor.discrete, nav.actor.hidden_dims, nav.actor.encoder.feature_dim
        (True, (256, 128), 1024)
    """
    if kind not in POLICY_KINDS:
        raise ValueError(f"policy.kind={kind!r} must be 'diffusion' or 'mlp'")
    presets = PRESETS if kind == "diffusion" else MLP_PRESETS
    if preset not in presets:
        raise ValueError(f"policy.preset={preset!r} is unknown for policy.kind={kind}; use one of {sorted(presets)}")
    if kind == "mlp" and goal_size is not None:
        raise ValueError(f"policy.goal_size={goal_size} is an option of the diffusion actor: use policy.kind=diffusion or goal_size=null")
    if kind == "diffusion" and task_features is not None:
        raise ValueError("task_features (text-conditioned multi-task BC) is an option of the single-action actor: use kind='mlp'")
    augment = GoalAugmentation(goal_augment, p=goal_augment_p) if parse_goal_augment(goal_augment) else None
    if kind == "diffusion":
        actor = ChunkedDiffusionActor(action_spec, image_size=image_size, horizon=horizon, n_action_steps=n_action_steps, preset=preset,
                                      num_inference_steps=num_inference_steps, timestep_spacing=timestep_spacing,
                                      goal_conditioned=goal_conditioned, goal_size=goal_size).to(device)
        loss = ChunkedDiffusionLoss(actor, goal_augment=augment)
        ema = PolicyEMA(actor)
        return Policy(actor, loss, ema, ema.module.as_multistep())
    sizes = MLP_PRESETS[preset]
    actor = GoalConditionedMLPActor(action_spec, image_size=image_size, discrete=isinstance(action_spec, (Categorical, OneHot)),
                                    encoder=sizes.encoder, feature_dim=sizes.feature_dim, hidden_dims=sizes.hidden_dims,
                                    goal_conditioned=goal_conditioned, task_features=task_features).to(device)
    loss = GoalConditionedBCLoss(actor, goal_augment=augment)
    ema = PolicyEMA(actor)
    return Policy(actor, loss, ema, ema.module)
