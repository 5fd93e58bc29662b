"""Data: the hindsight replay buffer and expert demonstrations (Meta-World's scripted experts, the kitchen's, LIBERO's)."""

from torchrl_vg.data.episode_writer import EpisodeWriter
from torchrl_vg.data.hindsight_replay_buffer import HindsightReplayBuffer
from torchrl_vg.data.demos import (
    ExpertDemos,
    ExpertEpisode,
    ScriptedExpertPolicy,
    load_expert_episodes,
    record_episodes,
    record_expert_episodes,
    save_expert_episode,
)
from torchrl_vg.data.kitchen_expert import KITCHEN_EXPERT_PLANS, KitchenExpertPolicy, KitchenOracle, record_kitchen_demos
from torchrl_vg.data.libero_expert import LIBERO_GRASPS, LiberoExpertPolicy, LiberoOracle, record_libero_demos

__all__ = [
    "KITCHEN_EXPERT_PLANS",
    "LIBERO_GRASPS",
    "ExpertDemos",
    "EpisodeWriter",
    "ExpertEpisode",
    "HindsightReplayBuffer",
    "KitchenExpertPolicy",
    "KitchenOracle",
    "LiberoExpertPolicy",
    "LiberoOracle",
    "ScriptedExpertPolicy",
    "load_expert_episodes",
    "record_episodes",
    "record_expert_episodes",
    "record_kitchen_demos",
    "record_libero_demos",
    "save_expert_episode",
]
