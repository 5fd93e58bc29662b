"""The paper's single-action goal-conditioned policy: ResNet18 + 3-layer MLP on (x_t, x_goal).

With a table of task-text features (``task_features``), the image features are concatenated with the text feature of
each row's ``"task_id"`` before the MLP: the paper's multi-task BC baseline ("concatenate the vision feature with the
task description feature", its appendix), one policy for several tasks.

Observation and goal are stacked channel-wise into one encoder; a 3-layer MLP maps the features to
one action: a continuous action in the spec's bounds (regressed with MSE), or logits over discrete
actions (cross-entropy), as for the visual navigation task. It is also the "single action" ablation
of the chunked diffusion actor, and the GCBC baseline's network.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Bounded, Categorical, OneHot, TensorSpec

from torchrl_vg import keys
from torchrl_vg.image_size import as_image_size
from torchrl_vg.modules.action_normalizer import ActionNormalizer, action_bounds
from torchrl_vg.modules.actor_keys import actor_keys
from torchrl_vg.modules.image_encoder import ENCODERS, ImageEncoder


class GoalConditionedMLPActor(TensorDictModuleBase):
    """``"pixels"`` and ``"goal_pixels"`` in, one ``"action"`` out.

    Args:
        action_spec: a ``Bounded`` spec (continuous) or a ``Categorical``/``OneHot`` spec (discrete).

    Keyword Args:
        image_size: ``H`` or ``(H, W)`` of the images.
        discrete: ``True`` for discrete actions (must match the spec).
        encoder: ``"resnet18"`` (the paper) or ``"small"`` (CPU).
        hidden_dim: width of the MLP's two hidden layers.
        hidden_dims: the widths of the hidden layers, one per layer; given, it replaces
            ``(hidden_dim, hidden_dim)``. The paper's navigation policy (its iTHOR table, MLP
            ``[(1024, 256), (256, 128), (128, 4)]``) is ``feature_dim=1024, hidden_dims=(256, 128)``.
        feature_dim: image feature size (the MLP's input).
        goal_conditioned: ``False`` sees the observation only (the BC baseline); ``True`` stacks the
            observation and the goal channel-wise (GCBC, and the paper's single-action ablation).
        in_keys: the observation and goal images read (default ``["pixels", "goal_pixels"]``; the
            observation alone when not ``goal_conditioned``).
        out_keys: where the action (and, discrete, the logits) go (default ``["action"]``,
            ``["action", "action_logits"]`` when discrete).
        task_features: ``[n_tasks, text_dim]`` features of the task texts (e.g. :class:`~torchrl_vg.video.MiniLMTextEncoder`'s),
            row ``i`` for task id ``i``; given, the actor also reads ``"task_id"`` (int64, as the replay buffer samples
            it) and concatenates that row to the image features. A frozen table, saved with the weights.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> actor = GoalConditionedMLPActor(Categorical(4), image_size=32, discrete=True, encoder="small")
        >>> td = TensorDict({"pixels": torch.zeros(2, 3, 32, 32, dtype=torch.uint8),
        ...                  "goal_pixels": torch.zeros(2, 3, 32, 32, dtype=torch.uint8)}, [2])
        >>> out = actor(td)
        >>> out["action"].shape, out["action"].dtype, out["action_logits"].shape
        (torch.Size([2]), torch.int64, torch.Size([2, 4]))

        The paper's navigation sizes, 1024-256-128-4:

        >>> nav = GoalConditionedMLPActor(Categorical(4), image_size=32, discrete=True, encoder="small", feature_dim=1024, hidden_dims=(256, 128))
        >>> [(m.in_features, m.out_features) for m in nav.mlp if isinstance(m, torch.nn.Linear)]
        [(1024, 256), (256, 128), (128, 4)]

        Multi-task BC: the text feature of each row's task next to its image features.

        >>> from torchrl.data import Bounded
        >>> bc = GoalConditionedMLPActor(Bounded(-1.0, 1.0, shape=(4,)), image_size=32, encoder="small", goal_conditioned=False,
        ...                              task_features=torch.randn(3, 8))
        >>> td = TensorDict({"pixels": torch.zeros(2, 3, 32, 32, dtype=torch.uint8), "task_id": torch.tensor([0, 2])}, [2])
        >>> bc.in_keys, bc(td)["action"].shape, bc.mlp[0].in_features
        (['pixels', 'task_id'], torch.Size([2, 4]), 264)
    """

    def __init__(
        self,
        action_spec: TensorSpec,
        *,
        image_size: int | Sequence[int],
        discrete: bool = False,
        encoder: str = "resnet18",
        hidden_dim: int = 256,
        hidden_dims: Sequence[int] | None = None,
        feature_dim: int = 256,
        goal_conditioned: bool = True,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        task_features: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        self.in_keys, self.out_keys = actor_keys(in_keys, out_keys, goal_conditioned, [keys.ACTION, keys.ACTION_LOGITS] if discrete else [keys.ACTION])
        if task_features is not None:
            if task_features.ndim != 2 or task_features.shape[0] < 1:
                raise ValueError(f"task_features of shape {tuple(task_features.shape)} must be [n_tasks, text_dim]: one row per task id")
            self.in_keys.append(keys.TASK_ID)
            self.register_buffer("task_features", task_features.detach().float().clone())
        else:
            self.task_features = None
        text_dim = 0 if task_features is None else task_features.shape[1]
        is_discrete_spec = isinstance(action_spec, (Categorical, OneHot))
        if discrete != is_discrete_spec:
            raise ValueError(
                f"discrete={discrete} does not match the action spec {type(action_spec).__name__}: use discrete=True "
                "with Categorical/OneHot specs and discrete=False with Bounded specs"
            )
        if encoder not in ENCODERS:
            raise ValueError(f"encoder={encoder!r} is unknown; use one of {ENCODERS}")
        self.image_size, self.discrete = as_image_size(image_size), discrete
        self.one_hot = isinstance(action_spec, OneHot)
        if discrete:
            self.n_actions = int(action_spec.space.n)
            out_dim = self.n_actions
        else:
            if not isinstance(action_spec, Bounded):
                raise TypeError(f"continuous actions need a Bounded spec, got {type(action_spec).__name__}")
            self.action_norm = ActionNormalizer(*action_bounds(action_spec))
            out_dim = action_spec.shape[-1]
        self.goal_conditioned = goal_conditioned
        self.encoder = ImageEncoder(encoder, feature_dim=feature_dim, in_channels=6 if goal_conditioned else 3)
        if min(self.image_size) < self.encoder.min_size:
            raise ValueError(f"image_size={self.image_size} is too small for the {encoder!r} encoder (>= {self.encoder.min_size})")
        hidden_dims = (hidden_dim, hidden_dim) if hidden_dims is None else tuple(hidden_dims)
        if not hidden_dims or not all(isinstance(d, int) and d >= 1 for d in hidden_dims):
            raise ValueError(f"hidden_dims={hidden_dims!r} must be one or more positive ints (a width per hidden layer)")
        self.hidden_dims = hidden_dims
        layers: list[nn.Module] = []
        for d_in, d_out in zip((feature_dim + text_dim, *hidden_dims), hidden_dims):
            layers += [nn.Linear(d_in, d_out), nn.ReLU()]
        self.mlp = nn.Sequential(*layers, nn.Linear(hidden_dims[-1], out_dim))

    def head(self, pixels: torch.Tensor, goal_pixels: torch.Tensor | None = None, task_id: torch.Tensor | None = None) -> torch.Tensor:
        """Raw outputs ``[B, out]``: logits (discrete) or the normalised action before clamping (``task_id`` ``[B]``:
        the rows of ``task_features``, when the actor has them)."""
        if not self.goal_conditioned:
            goal_pixels = None
        elif goal_pixels is None:
            raise ValueError("this actor is goal-conditioned: it needs goal_pixels (or build it with goal_conditioned=False)")
        for name, x in ((keys.PIXELS, pixels), (keys.GOAL_PIXELS, goal_pixels)):
            if x is None:
                continue
            if x.dtype != torch.uint8 or tuple(x.shape[-3:]) != (3, *self.image_size):
                raise ValueError(f"{name} must be uint8 [..., 3, {self.image_size[0]}, {self.image_size[1]}], got {x.dtype} {tuple(x.shape)}")
        images = pixels if goal_pixels is None else torch.cat([pixels, goal_pixels], dim=-3)
        features = self.encoder(images)
        if self.task_features is not None:
            features = torch.cat([features, self.task_text_features(task_id, len(features))], dim=-1)
        return self.mlp(features)

    def task_text_features(self, task_id: torch.Tensor | None, batch: int) -> torch.Tensor:
        """The rows of ``task_features`` for ``task_id`` (``[B]`` or ``[B, 1]``), checked: a missing or unknown id is an error."""
        n = self.task_features.shape[0]
        if task_id is None:
            raise ValueError(f"this actor is conditioned on {n} tasks' texts: it needs {keys.TASK_ID!r} (the task's row of task_features)")
        task_id = task_id.reshape(-1).to(self.task_features.device).long()
        if task_id.numel() != batch or bool(((task_id < 0) | (task_id >= n)).any()):
            raise ValueError(f"{keys.TASK_ID}={task_id.tolist()[:8]} must hold one id in [0, {n}) per image ({batch}): the demos' task ids")
        return self.task_features[task_id]

    def normalize(self, action: torch.Tensor) -> torch.Tensor:
        return self.action_norm.normalize(action)

    def denormalize(self, action: torch.Tensor) -> torch.Tensor:
        return self.action_norm.denormalize(action)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pixels = tensordict.get(self.in_keys[0])
        goal = tensordict.get(self.in_keys[1]) if self.goal_conditioned else None
        batch, device = pixels.shape[:-3], next(self.parameters()).device  # envs on CPU, actor anywhere
        goal = None if goal is None else goal.reshape(-1, *goal.shape[-3:]).to(device)
        task_id = tensordict.get(keys.TASK_ID, None) if self.task_features is not None else None
        out = self.head(pixels.reshape(-1, *pixels.shape[-3:]).to(device), goal, task_id).to(pixels.device)
        if self.discrete:
            index = out.argmax(-1)
            action = nn.functional.one_hot(index, self.n_actions) if self.one_hot else index
            tensordict.set(self.out_keys[1], out.reshape(*batch, -1))
            tensordict.set(self.out_keys[0], action.reshape(batch + action.shape[1:]))
        else:
            tensordict.set(self.out_keys[0], self.denormalize(out).reshape(*batch, -1))
        return tensordict
