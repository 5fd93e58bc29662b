"""The tensordict key names used across torchrl_vg, in one place.

TorchRL's own names are reused where they exist (``pixels``, ``observation``, ``action``, ``done``,
``terminated``, ``truncated``, ``is_init``, ``action_is_pad``, ``desired_goal``). Everything else that
torchrl_vg writes into a tensordict is named here, so that components agree on it.

Examples:
    >>> from torchrl_vg import keys
    >>> keys.PIXELS, keys.SUCCESS
    ('pixels', 'success')
"""

from __future__ import annotations

#: Camera image of the current step: uint8 ``[..., 3, H, W]``, upright, channels first.
PIXELS = "pixels"
#: Proprioceptive / simulator state, float32 (optional).
OBSERVATION = "observation"
#: The visual goal of the goal-conditioned policy: uint8 ``[..., 3, H, W]``.
GOAL_PIXELS = "goal_pixels"
#: Whether the task is solved at this step (bool ``[..., 1]``).
SUCCESS = "success"
#: The action executed by the env.
ACTION = "action"
#: A chunk of actions ``[..., h, A]`` predicted or sampled at once.
ACTION_CHUNK = "action_chunk"
#: Logits over discrete actions (discrete goal-conditioned policies).
ACTION_LOGITS = "action_logits"
#: TorchRL's per-step padding mask for action chunks.
ACTION_IS_PAD = "action_is_pad"
#: TorchRL's "first step of an episode" flag (written by ``InitTracker``).
IS_INIT = "is_init"
DONE = "done"
REWARD = "reward"
TERMINATED = "terminated"
TRUNCATED = "truncated"
#: Trajectory ids written by TorchRL collectors.
TRAJ_IDS = ("collector", "traj_ids")
#: Integer id of an episode's task (the buffer's ``tasks`` list gives its text).
TASK_ID = "task_id"
#: Episode id of each stored frame in the replay buffer's index storage.
EPISODE = "episode"
#: Whether a sampled slice came from the replay buffer's random-exploration pool.
FROM_RANDOM_POOL = "from_random_pool"
#: Per-env state of the chunked random policy (kept in the tensordict, restarted on ``is_init``).
RANDOM_CHUNK_MEAN = "random_chunk_mean"
RANDOM_CHUNK_STEP = "random_chunk_step"
#: The simulator's exact state, float64, that an oracle video model plans from (Meta-World: layout, qpos, qvel, mocap; the
#: kitchen: qpos, qvel; LIBERO: its flattened time, qpos, qvel).
SIM_STATE = "sim_state"
#: Index of the current subgoal frame in the plan, steps spent on it, and steps it is given.
SUBGOAL_INDEX = "subgoal_index"
SUBGOAL_STEPS = "subgoal_steps"
SUBGOAL_BUDGET = "subgoal_budget"
#: Per-env state of the AVDC baseline's controller (its plan's subgoals, phase, replans left), restarted on ``is_init``.
AVDC_STATE = "avdc_state"
#: The wrist (eye-in-hand) camera's metric depth, float32 ``[..., H, W]`` upright, and the end effector's world
#: position, float32 ``[..., 3]`` (``make_libero_env(..., grasp_probe=True)``), read by the grasp primitive.
WRIST_DEPTH = "wrist_depth"
EEF_POS = "eef_pos"
#: The range ``[low, high]`` of the z action the grasp primitive descends with before closing, float32 ``[..., 2]``
#: (per task: the release's table, ``torchrl_vg.envs.libero.GRASP_DESCENT``).
GRASP_DESCENT = "grasp_descent"
#: Per-env state of the grasp primitive (phase, policy steps, drawn descent), restarted on ``is_init``.
GRASP_STATE = "grasp_state"
