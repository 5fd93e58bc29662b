"""Data: the hindsight replay buffer and expert demonstrations."""

from torchrl_vg.data.episode_writer import EpisodeWriter
from torchrl_vg.data.hindsight_replay_buffer import HindsightReplayBuffer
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
    "EpisodeWriter",
    "ExpertEpisode",
    "HindsightReplayBuffer",
    "ScriptedExpertPolicy",
    "load_expert_episodes",
    "record_expert_episodes",
    "save_expert_episode",
]
