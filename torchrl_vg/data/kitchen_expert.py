"""A scripted expert for the Franka kitchen's subtasks, its demos and its oracle video model (the kitchen ships none of
them that install from here).

Written by hand because nothing installable provides one: the kitchen's own data sets (D4RL) are downloads, and
gymnasium-robotics has no scripted policy. Each subtask is a few waypoints around its handle, set where the handle is at
the episode's first step: an approach in front of it, a point beside it, then a push along the direction that opens it.
The end effector reaches each by damped least-squares inverse kinematics on its position (MuJoCo's site Jacobian over
the arm's 7 joints), commanded as the kitchen's normalised joint velocities; the fingers stay closed (a fist pushes).
:class:`KitchenOracle` plays the expert in a copy of the kitchen from the env's exact ``"sim_state"`` and returns frames
spaced to its success, as Meta-World's oracle does. The expert reads the state (``make_kitchen_env(..., state=True)``: its last 59 values, robot joints then objects') and keeps its
own copy of the kitchen's model for the kinematics, so it acts in any process.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import InitTracker, TransformedEnv

from torchrl_vg import keys
from torchrl_vg.data.demos import record_episodes
from torchrl_vg.envs.kitchen import KITCHEN_TASK_TEXTS, make_kitchen_env, make_kitchen_gym_env
from torchrl_vg.envs.pixel_env import find_pixel_wrapper
from torchrl_vg.expert_episode import ExpertDemos
from torchrl_vg.expert_oracle import ExpertOracle

#: subtask -> (the site of its handle, waypoints as offsets from it in metres, world frame); measured on the kitchen
#: of gymnasium-robotics 1.4 (tests/envs/test_kitchen_expert.py: 10 of 10 attempts succeed on each)
KITCHEN_EXPERT_PLANS: dict[str, tuple[str, tuple[tuple[float, float, float], ...]]] = {
    # the slide door opens along +x: start left of its handle, push right
    "slide cabinet": ("slide_site", ((-0.10, -0.10, 0.0), (-0.06, 0.0, 0.0), (0.36, 0.0, 0.0))),
    # the switch's lever turns about z when pushed along -x: start right of it, a little deeper, push left
    "light switch": ("light_site", ((0.10, -0.10, 0.0), (0.05, 0.03, 0.0), (-0.20, 0.03, 0.0))),
}

_ROBOT_DOFS, _OBJECT_QPOS = 9, slice(18, 39)  # the state: robot qpos (9), robot qvel (9), object qpos (21), object qvel (20)


class KitchenExpertPolicy(TensorDictModuleBase):
    """The kitchen's scripted expert for ``task`` (one of :data:`KITCHEN_EXPERT_PLANS`) as a TorchRL policy: reads
    ``"observation"`` (``make_kitchen_env(..., state=True)``'s state) and ``"is_init"`` (an ``InitTracker``: a new episode sets its waypoints), writes
    ``"action"`` (9 normalised joint velocities). Rows of a batch are separate episodes.

    Args:
        task: a kitchen subtask with a plan.

    Keyword Args:
        gain: the end effector's speed per metre of error (1/s), capped at ``max_speed`` (m/s).
        reach: how near a waypoint counts as reached (m).

    Examples:
        >>> from torchrl.envs import InitTracker, TransformedEnv
        >>> from torchrl_vg.envs import make_kitchen_env
        >>> env = TransformedEnv(make_kitchen_env("slide cabinet", image_size=16, state=True, seed=0, terminate_on_success=True), InitTracker())
        >>> td = env.rollout(120, KitchenExpertPolicy("slide cabinet"), break_when_any_done=True)
        >>> bool(td["next", "success"][-1]), td.shape[0] < 120
        (True, True)
        >>> env.close()
    """

    def __init__(self, task: str, *, gain: float = 25.0, max_speed: float = 1.0, reach: float = 0.03) -> None:
        super().__init__()
        if task not in KITCHEN_EXPERT_PLANS:
            raise ValueError(f"no kitchen expert for {task!r}: the expert knows {sorted(KITCHEN_EXPERT_PLANS)} "
                             "(add its handle's site and waypoints to KITCHEN_EXPERT_PLANS)")
        import mujoco

        env = make_kitchen_gym_env(task)
        robot = env.unwrapped.robot_env
        self._mujoco, self.model = mujoco, robot.model
        self._data = mujoco.MjData(self.model)
        self._act_rng = np.asarray(robot.act_rng[:7], dtype=np.float64)
        env.close()
        site, offsets = KITCHEN_EXPERT_PLANS[task]
        self._ee = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self._handle = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, site)
        self.task, self.offsets = task, np.asarray(offsets, dtype=np.float64)
        self.gain, self.max_speed, self.reach = gain, max_speed, reach
        self._anchors: dict[int, np.ndarray] = {}
        self._waypoint: dict[int, int] = {}
        self.in_keys, self.out_keys = [keys.OBSERVATION, keys.IS_INIT], [keys.ACTION]

    def __getstate__(self) -> dict:  # MuJoCo's model and data do not pickle: a copy rebuilds them
        raise TypeError("KitchenExpertPolicy holds MuJoCo objects: build one in each process (KitchenExpertPolicy(task))")

    def _kinematics(self, state: np.ndarray) -> None:
        d = self._data
        d.qpos[:_ROBOT_DOFS] = state[:_ROBOT_DOFS]
        d.qpos[_ROBOT_DOFS:] = state[_OBJECT_QPOS]
        self._mujoco.mj_kinematics(self.model, d)
        self._mujoco.mj_comPos(self.model, d)

    def _act(self, row: int, state: np.ndarray, new: bool) -> np.ndarray:
        self._kinematics(state)
        if new or row not in self._anchors:
            self._anchors[row], self._waypoint[row] = self._data.site_xpos[self._handle].copy(), 0
        while True:
            error = self._anchors[row] + self.offsets[self._waypoint[row]] - self._data.site_xpos[self._ee]
            if np.linalg.norm(error) >= self.reach or self._waypoint[row] == len(self.offsets) - 1:
                break
            self._waypoint[row] += 1
        velocity = self.gain * error
        velocity /= max(1.0, np.linalg.norm(velocity) / self.max_speed)
        jac = np.zeros((3, self.model.nv))
        self._mujoco.mj_jacSite(self.model, self._data, jac, None, self._ee)
        arm = jac[:, :7]
        joint_velocity = arm.T @ np.linalg.solve(arm @ arm.T + 1e-4 * np.eye(3), velocity)  # damped least squares
        action = np.full(9, -1.0)  # fingers closing
        action[:7] = np.clip(joint_velocity / self._act_rng, -1.0, 1.0)
        return action

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = tensordict.get(keys.OBSERVATION)
        if state.shape[-1] < 59:
            raise ValueError(f"the kitchen expert reads the 59-D state, got {state.shape[-1]}-D: make the env with make_kitchen_env(..., state=True)")
        init = tensordict.get(keys.IS_INIT, None)
        if init is None:
            raise KeyError("the kitchen expert needs 'is_init' to know when an episode starts: wrap the env with torchrl's InitTracker()")
        # make_kitchen_env's state flattens the kitchen's observation dict in key order: the subtask's achieved and desired
        # goals, then the 59-D robot + object state
        flat = state.reshape(-1, state.shape[-1])[:, -59:].detach().cpu().double().numpy()
        new = init.reshape(flat.shape[0], -1).any(-1).tolist()
        actions = np.stack([self._act(row, flat[row], new[row]) for row in range(flat.shape[0])]).astype(np.float32)
        tensordict.set(keys.ACTION, torch.from_numpy(actions).reshape(*state.shape[:-1], 9).to(state.device))
        return tensordict


def record_kitchen_demos(
    task: str,
    n_episodes: int,
    *,
    image_size: int | Sequence[int] = 128,
    seed: int = 0,
    keep_actions: bool = False,
    out_dir: str | Path | None = None,
    max_episode_steps: int = 120,
    progress: bool = True,
) -> ExpertDemos:
    """``n_episodes`` successful episodes of :class:`KitchenExpertPolicy` on a kitchen subtask (each from the kitchen's
    noisy initial state, seeded by ``seed``, to its first success), as :func:`~torchrl_vg.data.record_expert_episodes`
    records Meta-World's: the data of a video model, retrieval and the baselines.

    Examples:
        >>> demos = record_kitchen_demos("light switch", 1, image_size=16, progress=False)
        >>> len(demos), demos[0].task_text, demos[0].frames.dtype
        (1, 'turn on the light switch', torch.uint8)
    """
    policy = KitchenExpertPolicy(task)  # first: an unknown task is named before an env is built
    env = TransformedEnv(make_kitchen_env(task, image_size=image_size, max_episode_steps=max_episode_steps, state=True, seed=seed,
                                          terminate_on_success=True), InitTracker())
    return record_episodes(env, policy, n_episodes, keep_actions=keep_actions, out_dir=out_dir, max_episode_steps=max_episode_steps,
                           progress=progress)


class KitchenOracle(ExpertOracle):
    """The kitchen's oracle video model: :class:`KitchenExpertPolicy` in a copy of the kitchen, started from the env's
    exact state (``make_kitchen_env(..., sim_state=True)``), its frames spaced to its success (the success frame last).

    Examples:
        >>> env = make_kitchen_env("light switch", image_size=16, seed=0, sim_state=True)
        >>> td = env.reset()
        >>> oracle = KitchenOracle(image_size=16, num_frames=3)
        >>> plan = oracle.generate(td["pixels"][None], [env.task_text], sim_state=td["sim_state"][None])
        >>> plan.shape, plan.dtype, oracle.last_success
        (torch.Size([1, 3, 3, 16, 16]), torch.uint8, [True])
        >>> env.close()
    """

    name, env_hint = "the kitchen's oracle", "make the env with make_kitchen_env(..., sim_state=True)"

    def __init__(self, *, image_size: int | Sequence[int] = 128, camera=None, num_frames: int = 7, max_steps: int = 120) -> None:
        super().__init__(image_size=image_size, camera=camera, num_frames=num_frames, max_steps=max_steps)

    def rollout(self, text: str, state: np.ndarray, size: tuple[int, int]) -> tuple[list[np.ndarray], bool]:
        task = {t: name for name, t in KITCHEN_TASK_TEXTS.items()}.get(text)
        if task not in KITCHEN_EXPERT_PLANS:
            raise ValueError(f"the kitchen's oracle plans {sorted(KITCHEN_TASK_TEXTS[t] for t in KITCHEN_EXPERT_PLANS)}, not {text!r}")
        if task not in self._sims:
            env = make_kitchen_env(task, image_size=self.image_size, camera=self.camera, max_episode_steps=self.max_steps + 1, state=True)
            self._sims[task] = (env, find_pixel_wrapper(env), KitchenExpertPolicy(task))
        _, wrapper, expert = self._sims[task]
        wrapper.reset()
        robot = wrapper.unwrapped.robot_env
        nq, nv = robot.model.nq, robot.model.nv
        robot.set_state(state[:nq], state[nq:nq + nv])
        robot._last_robot_qpos = state[:9].copy()  # the arm's position commands are relative to it (FrankaRobot)
        observation = wrapper._observe(wrapper.unwrapped._get_obs(robot._get_obs()))
        self.check_size(observation[keys.PIXELS], size)
        frames = []
        for t in range(self.max_steps):
            action = expert._act(0, observation[keys.OBSERVATION][-59:].astype(np.float64), t == 0)
            observation, _, _, _, info = wrapper.step(action.astype(np.float32))
            frames.append(observation[keys.PIXELS])
            if bool(info[keys.SUCCESS][0]):
                return frames, True
        return frames, False
