"""Visual object navigation with discrete actions, on MiniWorld (stands in for the paper's iTHOR).

AI2-THOR downloads its simulator binary at run time, which these machines cannot do; MiniWorld is a
small pure-Python 3D world rendered with OpenGL (headless through EGL). Here: 4 scenes x 3 named
targets (12 tasks, like the paper's iTHOR set), a randomised start pose and object layout at every
reset, actions {move ahead, turn left, turn right, done}, and success only when the agent says
``done`` within 1 m of the target (its bounding circle), with the target inside its field of view and no wall between
them (MiniWorld has no such task: its own visibility test fades out objects beyond ~1.5 m, so the
line-of-sight check against the wall segments is written here). Episodes last 50 steps.

:class:`ObjectNavExpert` is the scripted expert (a shortest path on a grid over the free floor,
then turn to face the target and say done), for action-free demos and the oracle video model.
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
import os
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchrl_vg.envs.pixel_env import PixelTaskWrapper, to_torchrl
from torchrl_vg.expert_episode import ExpertDemos, ExpertEpisode, save_expert_episode
from torchrl_vg.headless import setup_headless
from torchrl_vg.image_size import as_image_size
from torchrl_vg.video_model import VideoModel

#: our discrete actions
MOVE_AHEAD, TURN_LEFT, TURN_RIGHT, DONE = 0, 1, 2, 3
ACTION_NAMES = ("move ahead", "turn left", "turn right", "done")

#: success radius (m), the agent's step (m) and turn (degrees): AI2-THOR-like
SUCCESS_DISTANCE, FORWARD_STEP, TURN_DEGREES = 1.0, 0.25, 30.0


@dataclass(frozen=True)
class _Target:
    kind: str  # "box" | "ball" | "key" | a MiniWorld mesh name
    color: str | None = None
    height: float = 0.5


#: scene -> its three targets (name -> how to build it)
SCENES: dict[str, dict[str, _Target]] = {
    "studio": {"office chair": _Target("office_chair", height=1.0), "red box": _Target("box", "red"), "medkit": _Target("medkit", height=0.4)},
    "apartment": {"desk": _Target("office_desk", height=0.8), "barrel": _Target("barrel", height=0.9), "blue ball": _Target("ball", "blue")},
    "office": {"traffic cone": _Target("cone", height=0.7), "green box": _Target("box", "green"), "potion": _Target("potion", height=0.4)},
    "house": {"yellow ball": _Target("ball", "yellow"), "duck": _Target("duckie", height=0.3), "purple box": _Target("box", "purple")},
}


def objectnav_tasks() -> list[tuple[str, str]]:
    """All ``(scene, target)`` pairs (12).

    Examples:
        >>> len(objectnav_tasks()), objectnav_tasks()[0]
        (12, ('studio', 'office chair'))
    """
    return [(scene, target) for scene, targets in SCENES.items() for target in targets]


def objectnav_task(scene: str, target: str) -> tuple[str, str]:
    """The ``(name, text)`` of one object-navigation task: the name its demos and env carry (``scene/target``) and
    the instruction its video model and policy read. (One place, so that a demo and its env always agree.)

    Examples:
        >>> objectnav_task("studio", "red box")
        ('studio/red box', 'go to the red box')
    """
    return f"{scene}/{target}", f"go to the {target}"


def _segments_cross(p, q, a, b) -> np.ndarray:
    """Whether segment p-q crosses each segment a[i]-b[i] (2-D points, vectorised over i)."""

    def orient(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])

    d1, d2 = orient(a, b, p), orient(a, b, q)
    d3, d4 = orient(p, q, a), orient(p, q, b)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def _load_texture_fast(cls, tex_path):
    """MiniWorld's ``Texture.load`` with the PNG decoded by Pillow.

    pyglet converts pixel formats with a Python regex over every pixel, most of an env's build time
    (figures in CONTRIBUTING.md's pitfalls). The same bytes (RGBA, rows bottom-up as pyglet orders
    them) go to the same GL calls.
    """
    import pyglet
    from PIL import Image
    from pyglet import gl

    img = Image.open(tex_path).convert("RGBA").transpose(Image.Transpose.FLIP_TOP_BOTTOM)
    data = img.tobytes()
    tex = pyglet.image.ImageData(img.width, img.height, "RGBA", data, pitch=img.width * 4).get_texture()
    gl.glEnable(tex.target)
    gl.glBindTexture(tex.target, tex.id)
    gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, gl.GL_RGB, img.width, img.height, 0, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, data)
    gl.glHint(gl.GL_GENERATE_MIPMAP_HINT, gl.GL_NICEST)
    gl.glGenerateMipmap(gl.GL_TEXTURE_2D)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_LINEAR)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER, gl.GL_LINEAR_MIPMAP_LINEAR)
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
    return tex


@contextlib.contextmanager
def _fast_textures():
    """MiniWorld loads textures with :func:`_load_texture_fast` inside this block, and with its own
    loader again after it (MiniWorld has no hook for it: ``Texture.load`` is swapped for the block).
    ``TORCHRL_VG_PYGLET_TEXTURES=1`` keeps pyglet's loader, to compare."""
    from miniworld import opengl

    if os.environ.get("TORCHRL_VG_PYGLET_TEXTURES") == "1":
        yield
        return
    own = opengl.Texture.__dict__["load"]
    opengl.Texture.load = classmethod(_load_texture_fast)
    try:
        yield
    finally:
        opengl.Texture.load = own


def _make_world_class():  # long: it holds the whole MiniWorld env class, defined once miniworld is imported
    """The MiniWorld env class (built lazily: importing miniworld opens pyglet)."""
    from gymnasium import spaces
    from miniworld.entity import Ball, Box, Key, MeshEnt
    from miniworld.miniworld import MiniWorldEnv
    from miniworld.params import DEFAULT_PARAMS

    class ObjectNavWorld(MiniWorldEnv):
        """One scene with its three objects; the task is to find ``target``."""

        def __init__(self, scene: str, target: str, *, max_episode_steps: int = 50, image_size: tuple[int, int] = (128, 128),
                     done_ends_episode: bool = False) -> None:
            self.scene, self.target_name = scene, target
            self.done_ends_episode = done_ends_episode
            params = DEFAULT_PARAMS.no_random()
            params.set("forward_step", FORWARD_STEP)
            params.set("forward_drift", 0.0)
            params.set("turn_step", TURN_DEGREES)
            with _fast_textures():  # the first reset, inside, builds the scene and loads its textures
                super().__init__(max_episode_steps=max_episode_steps, obs_width=image_size[1], obs_height=image_size[0], params=params, domain_rand=False)
            self.action_space = spaces.Discrete(4)
            self.last_obs: np.ndarray | None = None

        # -- the scenes ----------------------------------------------------------------------
        def _gen_world(self) -> None:
            if self.scene == "studio":
                rooms = [self.add_rect_room(0, 6, 0, 6)]
            elif self.scene == "apartment":
                rooms = [self.add_rect_room(0, 4, 0, 5), self.add_rect_room(4, 8, 0, 5)]
                self.connect_rooms(rooms[0], rooms[1], min_z=2.0, max_z=3.5)
            elif self.scene == "office":  # an L of three rooms
                rooms = [self.add_rect_room(0, 4, 0, 4), self.add_rect_room(4, 8, 0, 4), self.add_rect_room(4, 8, 4, 8)]
                self.connect_rooms(rooms[0], rooms[1], min_z=1.0, max_z=2.5)
                self.connect_rooms(rooms[1], rooms[2], min_x=5.0, max_x=6.5)
            else:  # house: four rooms around a cross of walls
                rooms = [self.add_rect_room(x, x + 3.5, z, z + 3.5) for z in (0, 3.5) for x in (0, 3.5)]
                self.connect_rooms(rooms[0], rooms[1], min_z=1.0, max_z=2.5)
                self.connect_rooms(rooms[2], rooms[3], min_z=4.5, max_z=6.0)
                self.connect_rooms(rooms[0], rooms[2], min_x=1.0, max_x=2.5)
                self.connect_rooms(rooms[1], rooms[3], min_x=4.5, max_x=6.0)
            self.objects = {}
            for name, spec in SCENES[self.scene].items():
                if spec.kind == "box":
                    ent = Box(color=spec.color, size=0.6)
                elif spec.kind == "ball":
                    ent = Ball(color=spec.color, size=0.5)
                elif spec.kind == "key":
                    ent = Key(color=spec.color)
                else:
                    ent = MeshEnt(mesh_name=spec.kind, height=spec.height, static=True)
                self.objects[name] = self.place_entity(ent)
            self.target = self.objects[self.target_name]
            self.place_agent()

        # -- success -------------------------------------------------------------------------
        def line_of_sight(self, a: np.ndarray, b: np.ndarray) -> bool:
            """No wall segment between floor points ``a`` and ``b`` (x, z)."""
            segs = np.asarray(self.wall_segs)
            if segs.size == 0:
                return True
            return not bool(_segments_cross(np.asarray(a), np.asarray(b), segs[:, 0, [0, 2]], segs[:, 1, [0, 2]]).any())

        def target_in_view(self) -> bool:
            """The target's centre is inside the horizontal field of view."""
            d = self.target.pos[[0, 2]] - self.agent.pos[[0, 2]]
            angle = math.atan2(-d[1], d[0])  # MiniWorld's heading convention: dir_vec = (cos, 0, -sin)
            off = (angle - self.agent.dir + math.pi) % (2 * math.pi) - math.pi
            aspect = self.obs_disp_width / self.obs_disp_height if hasattr(self, "obs_disp_height") else 1.0
            half_h = math.atan(math.tan(math.radians(self.agent.cam_fov_y) / 2) * aspect)
            return abs(off) <= half_h

        def distance_to_target(self) -> float:
            """From the agent's centre to the target's surface (its bounding circle), in metres."""
            return float(np.linalg.norm(self.target.pos[[0, 2]] - self.agent.pos[[0, 2]])) - self.target.radius

        def target_reached(self) -> bool:
            """Within 1 m, in view, and not behind a wall: what ``done`` is scored on."""
            return (
                self.distance_to_target() <= SUCCESS_DISTANCE
                and self.target_in_view()
                and self.line_of_sight(self.agent.pos[[0, 2]], self.target.pos[[0, 2]])
            )

        # -- simulator state (for the oracle) --------------------------------------------------
        def get_state(self) -> np.ndarray:
            """The agent's and the objects' poses: ``[x, y, z, heading]`` each, float64."""
            ents = [self.agent, *self.objects.values()]
            return np.concatenate([[*e.pos, e.dir] for e in ents]).astype(np.float64)

        def set_state(self, state: np.ndarray) -> None:
            """Puts the agent and the objects at the poses of :meth:`get_state` (same scene)."""
            ents = [self.agent, *self.objects.values()]
            state = np.asarray(state, dtype=np.float64).reshape(-1)
            if state.size != 4 * len(ents):
                raise ValueError(f"a state of {state.size} values does not fit scene {self.scene!r} (expected {4 * len(ents)})")
            for e, pose in zip(ents, state.reshape(-1, 4)):
                e.pos, e.dir = pose[:3].copy(), float(pose[3])
            self.last_obs = self.render_obs()

        # -- gymnasium API --------------------------------------------------------------------
        def reset(self, *, seed=None, options=None):
            with _fast_textures():  # a new layout may load textures not loaded yet
                obs, info = super().reset(seed=seed, options=options)
            self.last_obs = obs
            return obs, {**info, "success": False}

        def step(self, action):
            action = int(np.asarray(action).reshape(()))
            if not 0 <= action < 4:
                raise ValueError(f"action {action} is not one of 0..3 ({', '.join(ACTION_NAMES)})")
            if action == DONE:  # a done away from the target ends the episode only with done_ends_episode
                self.step_count += 1
                success = self.target_reached()
                truncated = self.step_count >= self.max_episode_steps
                return self.last_obs, float(success), success or self.done_ends_episode, truncated, {"success": success}
            native = {MOVE_AHEAD: self.actions.move_forward, TURN_LEFT: self.actions.turn_left, TURN_RIGHT: self.actions.turn_right}[action]
            obs, _, terminated, truncated, _ = super().step(native)
            self.last_obs = obs
            return obs, 0.0, terminated, truncated, {"success": False}

    return ObjectNavWorld


_WORLD_CLASS = None


def objectnav_scene(name: str) -> str:
    """``env.scene`` of object navigation's config, checked: one of :data:`SCENES`.

    Examples:
        >>> objectnav_scene("studio")
        'studio'
    """
    if name not in SCENES:
        raise ValueError(f"scene={name!r} is unknown; use one of {sorted(SCENES)}")
    return name


def make_objectnav_gym_env(scene: str, target: str, *, image_size: int | Sequence[int] = 128, max_episode_steps: int = 50,
                           done_ends_episode: bool = False):
    """The raw gymnasium (MiniWorld) env of one scene and target.

    ``done`` at the target succeeds and ends the episode. ``done`` anywhere else does nothing but take a step
    (``done_ends_episode=False``, the paper's: its env checks for success after every action, and AI2-THOR's ``Done`` is a
    no-op), or ends the episode as a failure (``True``, the ObjectNav challenge's STOP). With uniform random actions the
    latter ends random episodes after ~4 steps, so the random pool sees little beyond the start.

    Examples:
        >>> world = make_objectnav_gym_env("studio", "red box", image_size=16)
        >>> _ = world.reset(seed=0)
        >>> _, _, terminated, truncated, info = world.step(DONE)  # far from the box: a step, nothing more
        >>> terminated, truncated, info["success"]
        (False, False, False)
    """
    global _WORLD_CLASS
    objectnav_scene(scene)
    if target not in SCENES[scene]:
        raise ValueError(f"scene {scene!r} has no target {target!r}; its targets: {sorted(SCENES[scene])}")
    setup_headless()  # PYGLET_HEADLESS=true before pyglet loads (EGL, no display)
    try:
        if _WORLD_CLASS is None:
            _WORLD_CLASS = _make_world_class()
    except ImportError as err:
        raise ImportError(f"the navigation env needs miniworld: pip install 'torchrl_vg[nav]' ({err})") from err
    try:
        # MiniWorld prints "Falling back to num_samples=4" on stdout for every env (MSAA 8 -> 4)
        with contextlib.redirect_stdout(io.StringIO()):
            return _WORLD_CLASS(scene, target, max_episode_steps=max_episode_steps, image_size=as_image_size(image_size),
                                done_ends_episode=done_ends_episode)
    except Exception as err:
        if "Display" in type(err).__name__ or "EGL" in str(err) or "GL" in type(err).__name__:
            raise RuntimeError(
                f"MiniWorld could not open a GL context ({type(err).__name__}: {err}); it renders headless with "
                "PYGLET_HEADLESS=true and EGL (apt-get install -y libegl1 libgl1-mesa-dri), or run under xvfb-run"
            ) from err
        raise


def make_objectnav_env(
    scene: str,
    target: str,
    *,
    image_size: int | Sequence[int] = 128,
    max_episode_steps: int = 50,
    seed: int | None = None,
    sim_state: bool = False,
    done_ends_episode: bool = False,
    device: str | torch.device | None = None,
):
    """One object-navigation task as a TorchRL env: uint8 ``"pixels"``, bool ``"success"``,
    a categorical action (0 move ahead, 1 turn left, 2 turn right, 3 done), the task text;
    ``sim_state=True`` adds the poses ``"sim_state"`` that :class:`ObjectNavOracle` plans from;
    ``done_ends_episode``: whether a ``done`` away from the target ends the episode (see :func:`make_objectnav_gym_env`).

    Examples:
        >>> env = make_objectnav_env("studio", "red box", image_size=32, seed=0)
        >>> td = env.rollout(3, break_when_any_done=False)
        >>> td["pixels"].shape, td["action"].dtype, env.task_text, env.action_spec.space.n
        (torch.Size([3, 3, 32, 32]), torch.int64, 'go to the red box', 4)
        >>> env.close()
    """
    world = make_objectnav_gym_env(scene, target, image_size=image_size, max_episode_steps=max_episode_steps,
                                   done_ends_episode=done_ends_episode)
    name, text = objectnav_task(scene, target)
    wrapped = PixelTaskWrapper(
        world,
        render_pixels=lambda: np.ascontiguousarray(world.last_obs.transpose(2, 0, 1)),
        task_name=name,
        task_text=text,
        success_fn=lambda info: info["success"],
        extra_observations={"sim_state": world.get_state} if sim_state else None,
    )
    return to_torchrl(wrapped, device=device, seed=seed, categorical_actions=True)


def make_objectnav_envs(scene: str, **kwargs) -> dict:
    """Task text -> env factory for the three targets of a scene (for the multi-task collector).

    Examples:
        >>> sorted(make_objectnav_envs("studio", image_size=32))
        ['go to the medkit', 'go to the office chair', 'go to the red box']
    """
    objectnav_scene(scene)
    return {objectnav_task(scene, t)[1]: functools.partial(make_objectnav_env, scene, t, **kwargs) for t in SCENES[scene]}


class ObjectNavExpert:
    """Scripted expert: the shortest grid path over the free floor, then face the target, then done.

    Args:
        world: the MiniWorld env (``make_objectnav_gym_env`` or ``env._env.unwrapped``).
        cell: grid resolution in metres.

    Examples:
        >>> world = make_objectnav_gym_env("studio", "red box", image_size=32)
        >>> _ = world.reset(seed=0)
        >>> expert, info = ObjectNavExpert(world), {}
        >>> for _ in range(50):
        ...     _, _, done, _, info = world.step(expert.act())
        ...     if done:
        ...         break
        >>> info["success"]
        True
    """

    def __init__(self, world, *, cell: float = 0.25) -> None:
        self.world, self.cell = world, cell
        self._grid_for, self._grid = None, None  # the free-floor grid of the current episode
        self._last: tuple | None = None  # (agent position, action) of the previous call
        self._recovery: list[int] = []  # forced actions after a blocked move
        self._rng = np.random.default_rng(0)  # its own: the env's stream draws the layouts

    def _free_grid(self):
        w, c = self.world, self.cell
        if self._grid_for is not w.agent:  # MiniWorld makes a new Agent at every reset
            xs = np.arange(w.min_x + c / 2, w.max_x, c)
            zs = np.arange(w.min_z + c / 2, w.max_z, c)
            self._grid = xs, zs, np.array([[self._free(x, z) for z in zs] for x in xs])
            self._grid_for = w.agent
        return self._grid

    def _free(self, x: float, z: float) -> bool:
        from miniworld.math import intersect_circle_segs

        w = self.world
        p = np.array([x, 0.0, z])
        if not any(room.point_inside(p) for room in w.rooms):
            return False
        radius = w.agent.radius * 1.05  # a little margin: MiniWorld refuses moves into contact
        if intersect_circle_segs(p, radius, w.wall_segs):
            return False
        return all(np.linalg.norm(ent.pos[[0, 2]] - p[[0, 2]]) >= ent.radius + radius for ent in w.entities if ent is not w.agent)

    def _clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        """The agent's body can slide from ``a`` to ``b`` (x, z) without touching anything."""
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / 0.1)) + 1)
        return all(self._free(*(a + (b - a) * t)) for t in np.linspace(0.0, 1.0, n)[1:])

    def _path(self) -> list[np.ndarray]:
        w, c = self.world, self.cell
        xs, zs, free = self._free_grid()
        goal_xz = w.target.pos[[0, 2]]
        reach = SUCCESS_DISTANCE - 0.2 + w.target.radius
        start = (int(np.clip((w.agent.pos[0] - w.min_x) // c, 0, len(xs) - 1)), int(np.clip((w.agent.pos[2] - w.min_z) // c, 0, len(zs) - 1)))
        prev = {start: None}
        queue, end = deque([start]), None
        while queue:
            i, j = queue.popleft()
            here = np.array([xs[i], zs[j]])
            if np.linalg.norm(here - goal_xz) <= reach and w.line_of_sight(here, goal_xz):
                end = (i, j)
                break
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
                n = (i + di, j + dj)
                if 0 <= n[0] < len(xs) and 0 <= n[1] < len(zs) and n not in prev and free[n]:
                    prev[n] = (i, j)
                    queue.append(n)
        if end is None:
            return [goal_xz]
        path = []
        while end is not None:
            path.append(np.array([xs[end[0]], zs[end[1]]]))
            end = prev[end]
        return path[::-1]

    def _turn_towards(self, xz: np.ndarray) -> int | None:
        w = self.world
        d = xz - w.agent.pos[[0, 2]]
        off = (math.atan2(-d[1], d[0]) - w.agent.dir + math.pi) % (2 * math.pi) - math.pi
        if abs(off) <= math.radians(TURN_DEGREES) / 2:
            return None
        return TURN_LEFT if off > 0 else TURN_RIGHT

    def act(self) -> int:
        """The next action (0..3) from the world's current state."""
        w = self.world
        pos = w.agent.pos.copy()
        if self._last is not None and self._last[1] == MOVE_AHEAD and np.allclose(self._last[0], pos):
            # the last move was blocked (a corner or an object): turn away and step aside
            self._recovery = [TURN_LEFT, MOVE_AHEAD] if self._rng_turn() else [TURN_RIGHT, MOVE_AHEAD]
        action = self._recovery.pop(0) if self._recovery else self._plan()
        self._last = (pos, action)
        return action

    def _rng_turn(self) -> bool:
        return bool(self._rng.integers(2))

    def _plan(self) -> int:
        w = self.world
        goal = w.target.pos[[0, 2]]
        if w.distance_to_target() <= SUCCESS_DISTANCE - 0.1 and w.line_of_sight(w.agent.pos[[0, 2]], goal):
            turn = self._turn_towards(goal)
            return DONE if turn is None and w.target_reached() else (turn if turn is not None else MOVE_AHEAD)
        path = self._path()
        # the farthest waypoint still in a straight, wall-free line
        here = w.agent.pos[[0, 2]]
        way = goal if len(path) <= 2 else path[1]  # at the end of the path: straight to the target
        for point in path[2:]:
            if np.linalg.norm(point - here) > 1.5 or not self._clear(here, point):
                break
            way = point
        turn = self._turn_towards(way)
        return MOVE_AHEAD if turn is None else turn


def _task_of_text(text: str) -> tuple[str, str]:
    for scene, target in objectnav_tasks():
        if text in objectnav_task(scene, target):  # its text or its name
            return scene, target
    raise ValueError(f"{text!r} is not an object-navigation task; e.g. 'go to the red box' (targets: {[t for _, t in objectnav_tasks()]})")


def _expert_rollout(world, expert: ObjectNavExpert, max_steps: int) -> tuple[list[np.ndarray], list[int], bool]:
    frames, actions, success = [world.last_obs], [], False
    for _ in range(max_steps):
        action = expert.act()
        _, _, terminated, truncated, info = world.step(action)
        frames.append(world.last_obs)
        actions.append(action)
        if terminated or truncated:
            success = bool(info["success"])
            break
    return frames, actions, success


def record_objectnav_demos(
    scene: str,
    target: str,
    n_episodes: int,
    *,
    image_size: int | Sequence[int] = 128,
    seed: int = 0,
    max_episode_steps: int = 50,
    keep_actions: bool = False,
    out_dir=None,
    max_attempts: int | None = None,
):
    """Successful :class:`ObjectNavExpert` episodes (frames, optionally actions) with fresh layouts,
    as :func:`~torchrl_vg.data.record_expert_episodes` gives them for Meta-World.

    Examples:
        >>> demos = record_objectnav_demos("studio", "medkit", 2, image_size=32, seed=0, keep_actions=True)
        >>> len(demos), demos[0].frames.dtype, demos[0].task_text, int(demos[0].actions[-1, 0])
        (2, torch.uint8, 'go to the medkit', 3)
    """
    world = make_objectnav_gym_env(scene, target, image_size=image_size, max_episode_steps=max_episode_steps)
    demos, attempt, limit = ExpertDemos(), 0, max_attempts or 3 * n_episodes + 10
    while len(demos) < n_episodes and attempt < limit:
        world.reset(seed=seed + attempt)
        attempt += 1
        frames, actions, success = _expert_rollout(world, ObjectNavExpert(world), max_episode_steps)
        if not success:
            demos.n_failed += 1
            continue
        episode = ExpertEpisode(
            torch.from_numpy(np.stack(frames).transpose(0, 3, 1, 2).copy()), *objectnav_task(scene, target),
            torch.tensor(actions, dtype=torch.float32).reshape(-1, 1) if keep_actions else None,
        )
        demos.episodes.append(episode)
        if out_dir is not None:
            save_expert_episode(episode, Path(out_dir) / f"{scene}_{target.replace(' ', '_')}_{len(demos) - 1:04d}.npz")
    world.close()
    return demos


class ObjectNavOracle(VideoModel):
    """The oracle video model of navigation: :class:`ObjectNavExpert` in a copy of the scene, from the
    env's ``"sim_state"``, frames spaced to its success (the ``done`` view last).

    Examples:
        >>> env = make_objectnav_env("studio", "red box", image_size=32, seed=0, sim_state=True)
        >>> td = env.reset()
        >>> oracle = ObjectNavOracle(image_size=32)
        >>> plan = oracle.generate(td["pixels"][None], [env.task_text], sim_state=td["sim_state"][None])
        >>> plan.shape, plan.dtype, oracle.last_success
        (torch.Size([1, 7, 3, 32, 32]), torch.uint8, [True])
    """

    condition_keys = ("sim_state",)

    def __init__(self, *, image_size: int | Sequence[int] = 128, num_frames: int = 7, max_steps: int = 50) -> None:
        self.image_size, self.num_frames, self.max_steps = image_size, num_frames, max_steps
        self._worlds: dict[tuple[str, str], object] = {}
        self.last_success: list[bool] = []

    def generate(self, pixels: torch.Tensor, tasks: Sequence[str], *, num_frames: int | None = None, generator=None, sim_state=None) -> torch.Tensor:
        VideoModel.check_inputs(pixels, tasks)
        if sim_state is None:
            raise ValueError("the oracle needs the env's sim_state: make the env with make_objectnav_env(..., sim_state=True)")
        n, plans, self.last_success = num_frames or self.num_frames, [], []
        for i, text in enumerate(tasks):
            key = _task_of_text(text)
            if key not in self._worlds:
                self._worlds[key] = make_objectnav_gym_env(*key, image_size=self.image_size, max_episode_steps=self.max_steps)
            world = self._worlds[key]
            world.reset(seed=0)  # the scene's rooms; the poses come from sim_state
            world.set_state(sim_state[i].detach().cpu().numpy())
            frames, _, success = _expert_rollout(world, ObjectNavExpert(world), self.max_steps)
            last = len(frames) - 1
            picks = np.stack([frames[round((k + 1) * last / n)] for k in range(n)])  # [T, H, W, 3]
            plans.append(torch.from_numpy(picks.transpose(0, 3, 1, 2).copy()))
            self.last_success.append(success)
        return torch.stack(plans).to(pixels.device)
