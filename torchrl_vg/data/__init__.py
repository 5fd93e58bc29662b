"""Data: expert demonstrations (and, later, the hindsight replay buffer)."""

from torchrl_vg.data.demos import (
    ExpertDemos,
    ExpertEpisode,
    ScriptedExpertPolicy,
    load_expert_episodes,
    record_expert_episodes,
    save_expert_episode,
)

__all__ = [
    "ExpertDemos",
    "ExpertEpisode",
    "ScriptedExpertPolicy",
    "load_expert_episodes",
    "record_expert_episodes",
    "save_expert_episode",
]
