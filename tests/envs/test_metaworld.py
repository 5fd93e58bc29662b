import functools
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from torchrl_vg.envs import (
    PAPER_TASKS,
    make_metaworld_env,
    make_metaworld_gym_env,
    resolve_task,
    task_text,
)

pytestmark = pytest.mark.metaworld


def test_pixels_success_and_done_contract():
    env = make_metaworld_env("door-open", image_size=(48, 64), max_episode_steps=20, seed=0, state="proprio")
    check_env_specs(env)
    td = env.rollout(25, break_when_any_done=False)
    assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (25, 3, 48, 64)
    assert td["next", "pixels"].shape == (25, 3, 48, 64)
    assert td["observation"].shape == (25, 4) and td["observation"].dtype == torch.float32
    assert td["next", "success"].dtype == torch.bool and td["next", "success"].shape == (25, 1)
    assert td["success"].dtype == torch.bool
    # Meta-World never terminates by itself; it truncates at the step limit, then the rollout resets.
    truncated = td["next", "truncated"].squeeze(-1)
    assert truncated.nonzero().squeeze(-1).tolist() == [19]
    assert torch.equal(td["next", "done"], td["next", "truncated"] | td["next", "terminated"])
    assert not td["next", "terminated"].any()
    assert td["pixels"].float().std() > 10  # a real image, not a blank frame
    assert env.task_name == "door-open-v3" and env.task_text == "open the door"
    env.close()


def _marker_row(env, z):
    """Row of a blue marker drawn at height ``z`` above the table, in the env's frame."""
    model, data = env.unwrapped.model, env.unwrapped.data
    site = model.site("goal").id
    model.site_size[site] = 0.03
    model.site_rgba[site] = [0, 0, 1, 1]
    data.site_xpos[site] = [0.0, 0.7, z]  # the renderer reads positions from data directly
    r, g, b = env._render_pixels().astype(int)
    rows, _ = np.nonzero((b > 80) & (r < 50) & (g < 50))
    assert rows.size > 0, "marker not visible"
    return rows.mean()


def test_frames_are_upright():
    """A marker moved up in the world moves up in the image (Meta-World's camera is upside down)."""
    env = make_metaworld_gym_env("door-open", image_size=64, seed=0)
    env.reset(seed=0)
    low, high = _marker_row(env, 0.10), _marker_row(env, 0.25)
    assert high < low - 3, (low, high)
    env.close()


def _first_layouts(seed, n=3, **kwargs):
    env = make_metaworld_env("door-open", image_size=32, seed=seed, state="full", **kwargs)
    layouts = [env.reset()["observation"][4:7].clone() for _ in range(n)]
    env.close()
    return torch.stack(layouts)


def test_random_init_is_fresh_per_reset_and_reproducible():
    a, b, c = _first_layouts(0), _first_layouts(0), _first_layouts(1)
    assert torch.equal(a, b)
    assert not torch.allclose(a[0], a[1]) and not torch.allclose(a[1], a[2])
    assert not torch.allclose(a, c)
    fixed = _first_layouts(0, random_init=False)
    assert torch.equal(fixed[0], fixed[1]) and torch.equal(fixed[1], fixed[2])


def test_unknown_task_lists_valid_ones():
    with pytest.raises(ValueError, match="unknown Meta-World task 'door-opne'.*door-open-v3"):
        make_metaworld_env("door-opne")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"image_size": 0}, "image_size=0"),
        ({"image_size": (64, 64, 3)}, r"image_size=\(64, 64, 3\)"),
        ({"camera": "nope"}, "camera='nope'.*corner"),
        ({"max_episode_steps": 0}, "max_episode_steps=0"),
        ({"state": "joints"}, "state='joints'"),
    ],
)
def test_bad_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_metaworld_env("door-open", **{"image_size": 32, **kwargs})


def test_wrong_action_dimension_is_named():
    env = make_metaworld_env("door-open", image_size=32)
    td = env.reset()
    td["action"] = torch.zeros(3)
    with pytest.raises(ValueError, match=r"action of shape \(3,\).*\(4,\)"):
        env.step(td)
    env.close()


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_paper_tasks_build_and_follow_specs(task):
    env = make_metaworld_env(task, image_size=32, seed=0)
    check_env_specs(env)
    assert env.task_text == task_text(task) and resolve_task(task) == env.task_name
    env.close()


def test_terminate_on_success_ends_the_episode():
    from torchrl_vg.data import ScriptedExpertPolicy

    env = make_metaworld_env("handle-press", image_size=32, seed=0, state="full", terminate_on_success=True)
    td = env.rollout(200, ScriptedExpertPolicy("handle-press"))
    assert td.shape[0] < 200
    assert td["next", "success"][-1].item() and td["next", "terminated"][-1].item()
    assert not td["next", "success"][:-1].any()
    env.close()


def test_closing_one_env_does_not_blacken_the_next():
    import gc

    first = make_metaworld_gym_env("door-open", image_size=32, seed=0)
    first.reset(seed=0)
    second = make_metaworld_gym_env("door-open", image_size=32, seed=0)
    obs, _ = second.reset(seed=0)
    first.close()
    del first
    gc.collect()
    again = second.unwrapped  # same state, rendered again after the other env is gone
    assert again is not None
    after = second._render_pixels()
    assert after.std() > 10 and np.array_equal(obs["pixels"], after)
    third = make_metaworld_gym_env("door-open", image_size=32, seed=0)
    obs3, _ = third.reset(seed=0)
    assert np.array_equal(obs3["pixels"], obs["pixels"])
    second.close()
    third.close()


def test_serial_and_parallel_envs():
    make = functools.partial(make_metaworld_env, "door-open", image_size=32, max_episode_steps=10)
    serial = SerialEnv(2, make)
    serial.set_seed(0)
    check_env_specs(serial)
    assert serial.task_text == ["open the door", "open the door"]
    serial.close()
    parallel = ParallelEnv(2, make)
    parallel.set_seed(0)
    check_env_specs(parallel)
    td = parallel.rollout(12, break_when_any_done=False)
    assert td["pixels"].shape == (2, 12, 3, 32, 32) and td["next", "success"].dtype == torch.bool
    assert td["next", "truncated"][:, 9].all()
    # the two workers got different seeds, so different layouts
    assert not torch.equal(td["pixels"][0, 0], td["pixels"][1, 0])
    assert list(parallel.task_text) == ["open the door", "open the door"]
    parallel.close()


def _run(code, env):
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


def test_headless_egl_by_default():
    """Importing changes nothing; the factory sets EGL up itself, after mujoco was imported."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    code = (
        "import os\n"
        "from torchrl_vg.envs import make_metaworld_env\n"
        "assert 'MUJOCO_GL' not in os.environ\n"
        "env = make_metaworld_env('door-open', image_size=32, seed=0)\n"
        "print(os.environ['MUJOCO_GL'], bool(env.reset()['pixels'].float().std() > 5))\n"
        "env.close()\n"
    )
    out = _run(code, env)
    assert out.stdout.strip().splitlines()[-1:] == ["egl True"], out.stderr[-2000:]


def test_no_gl_backend_gives_one_clear_error():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "PYOPENGL_PLATFORM")}
    env["MUJOCO_GL"] = "glfw"  # needs a display, which this machine does not have
    code = (
        "from torchrl_vg.envs import make_metaworld_env\n"
        "try:\n    make_metaworld_env('door-open', image_size=32)\n"
        "except RuntimeError as e:\n    print('ERR', e)\n"
    )
    out = _run(code, env)
    line = [line for line in out.stdout.splitlines() if line.startswith("ERR")]
    assert line, out.stdout + out.stderr
    assert "MUJOCO_GL=glfw" in line[0] and "apt-get install -y libegl1" in line[0] and "libosmesa6" in line[0]


def test_importing_torch_stack_after_rendering_does_not_crash():
    code = (
        "from torchrl_vg.envs.rendering import MujocoPixelRenderer\n"
        "import mujoco\n"
        "m = mujoco.MjModel.from_xml_string(\"<mujoco><worldbody><geom type='sphere' size='.1'/></worldbody></mujoco>\")\n"
        "r = MujocoPixelRenderer(m, 16); r.render_pixels(mujoco.MjData(m))\n"
        "import tensordict, torchrl.collectors\n"
        "print('ok')\n"
    )
    out = _run(code, dict(os.environ))
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), (out.returncode, out.stderr[-500:])
