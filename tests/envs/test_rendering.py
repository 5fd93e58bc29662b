import mujoco
import numpy as np
import pytest

from torchrl_vg.envs.mesh_simplification import simplify_meshes
from torchrl_vg.envs.rendering import MujocoPixelRenderer

XML = (
    "<mujoco><worldbody><light pos='0 0 3'/>"
    "<geom name='collision' type='box' size='.1 .1 .1' group='0'/>"
    "<geom name='visual' type='sphere' size='.1' group='1'/>"
    "</worldbody></mujoco>"
)


def test_hidden_geom_groups_are_not_drawn():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    for hidden, names in (((), {"collision", "visual"}), ((0,), {"visual"})):
        renderer = MujocoPixelRenderer(model, 16, hidden_geom_groups=hidden)
        renderer.render_pixels(data)
        drawn = {model.geom(renderer.scene.geoms[i].objid).name for i in range(renderer.scene.ngeom)}
        renderer.close()
        assert drawn == names


def test_bad_geom_group_is_named():
    model = mujoco.MjModel.from_xml_string(XML)
    with pytest.raises(ValueError, match=r"hidden_geom_groups contains 9"):
        MujocoPixelRenderer(model, 16, hidden_geom_groups=(9,))


def _ball_xml(n_points: int, texcoord: bool = False) -> str:
    points = np.random.default_rng(0).normal(size=(n_points, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    vertex = " ".join(map(str, points.ravel()))
    mesh = f"<mesh name='ball' vertex='{vertex}'/>"
    if texcoord:  # one texture coordinate per vertex: the mesh counts as textured
        mesh = f"<mesh name='ball' vertex='{vertex}' texcoord='{' '.join(['0.5'] * 2 * n_points)}'/>"
    return (
        f"<mujoco><asset>{mesh}</asset><worldbody><light pos='0 0 3'/>"
        "<camera name='front' pos='0 -3 0' xyaxes='1 0 0 0 0 1'/>"
        "<body name='b' pos='0 0 0'><freejoint/><geom type='mesh' mesh='ball'/></body>"
        "</worldbody></mujoco>"
    )


def test_simplify_meshes_reduces_untextured_meshes_only_and_leaves_the_model_alone():
    model = mujoco.MjModel.from_xml_string(_ball_xml(3000))
    before = int(model.mesh_facenum[0])
    simple = simplify_meshes(model, 300)
    assert before > 3000 and 0 < int(simple.mesh_facenum[0]) <= 300
    assert int(model.mesh_facenum[0]) == before  # the original keeps every face
    faces = simple.mesh_face[: int(simple.mesh_facenum[0])]
    assert faces.min() >= 0 and faces.max() < int(model.mesh_vertnum[0])  # the mesh's own vertices
    assert len({tuple(sorted(f)) for f in faces.tolist()}) == len(faces)  # no duplicate triangles
    textured = mujoco.MjModel.from_xml_string(_ball_xml(3000, texcoord=True))
    assert int(simplify_meshes(textured, 300).mesh_facenum[0]) == int(textured.mesh_facenum[0])
    with pytest.raises(ValueError, match=r"max_faces=2 is not valid"):
        simplify_meshes(model, 2)


def test_simplified_renderer_follows_the_live_model_and_data():
    model = mujoco.MjModel.from_xml_string(_ball_xml(3000))
    data = mujoco.MjData(model)
    exact = MujocoPixelRenderer(model, 48, camera="front")
    simple = MujocoPixelRenderer(model, 48, camera="front", max_mesh_faces=200)
    try:
        for x in (0.0, 0.8):  # the ball moves: both renderers must see it at the same place
            data.qpos[0] = x
            mujoco.mj_forward(model, data)
            a = exact.render_pixels(data).astype(np.int16)
            b = simple.render_pixels(data).astype(np.int16)
            lit = (a.sum(0) > 0).nonzero()
            assert abs(lit[1].mean() - (b.sum(0) > 0).nonzero()[1].mean()) < 1.0
            assert 0 < np.abs(a - b).mean() < 12.0  # coarser facets (200 of ~6k), same picture
    finally:
        exact.close()
        simple.close()


@pytest.mark.metaworld
def test_simplified_metaworld_frames_are_close_to_the_exact_ones():
    from torchrl_vg.envs.metaworld import make_metaworld_gym_env

    envs = [make_metaworld_gym_env("door-open", image_size=64, seed=0, max_mesh_faces=m) for m in (None, 2000)]
    try:
        frames = [env.reset(seed=3)[0]["pixels"].astype(np.int16) for env in envs]
        for _ in range(10):
            action = np.full(4, 0.5, np.float32)
            frames += [env.step(action)[0]["pixels"].astype(np.int16) for env in envs]
        exact, simple = np.stack(frames[0::2]), np.stack(frames[1::2])
        assert 0 < np.abs(exact - simple).mean() < 1.5
    finally:
        for env in envs:
            env.close()


def test_downscale_textures_shrinks_each_face_by_its_block_means_and_leaves_the_model_alone():
    from torchrl_vg.envs.rendering import downscale_textures

    xml = ("<mujoco><asset><texture name='flat' type='2d' builtin='checker' width='40' height='24'/>"
           "<texture name='sky' type='skybox' builtin='gradient' width='32' height='32'/>"
           "<texture name='small' type='2d' builtin='flat' width='8' height='8'/></asset></mujoco>")
    model = mujoco.MjModel.from_xml_string(xml)
    sizes = [(int(model.tex_width[i]), int(model.tex_height[i])) for i in range(model.ntex)]
    assert sizes == [(40, 24), (32, 192), (8, 8)]  # a skybox: six square faces stacked
    small = downscale_textures(model, 16)
    assert [(int(small.tex_width[i]), int(small.tex_height[i])) for i in range(small.ntex)] == [(13, 12), (16, 96), (8, 8)]
    assert [(int(model.tex_width[i]), int(model.tex_height[i])) for i in range(model.ntex)] == sizes  # a copy
    # each new pixel is the mean of its block (a whole factor per axis: 3 across, 2 down; the skybox's 2x2), face by face
    adr, c = int(model.tex_adr[0]), int(model.tex_nchannel[0])
    full = model.tex_data[adr:adr + 40 * 24 * c].reshape(24, 40, c).astype(float)
    got = small.tex_data[adr:adr + 13 * 12 * c].reshape(12, 13, c)
    assert np.abs(got - full[:24, :39].reshape(12, 2, 13, 3, c).mean((1, 3))).max() <= 0.5
    adr = int(model.tex_adr[1])
    faces = model.tex_data[adr:adr + 32 * 192 * c].reshape(6, 32, 32, c).astype(float)
    got = small.tex_data[adr:adr + 16 * 96 * c].reshape(6, 16, 16, c)
    assert np.abs(got - faces.reshape(6, 16, 2, 16, 2, c).mean((2, 4))).max() <= 0.5
    with pytest.raises(ValueError, match="max_texture_size=0 must be an int >= 1"):
        downscale_textures(model, 0)
    thin = mujoco.MjModel.from_xml_string(
        "<mujoco><asset><texture name='t' type='2d' builtin='checker' width='8' height='48'/></asset></mujoco>")
    thin = downscale_textures(thin, 4)  # a factor per axis: never a side of 0
    assert (int(thin.tex_width[0]), int(thin.tex_height[0])) == (4, 4)
    MujocoPixelRenderer(model, 16, max_texture_size=16).close()  # a context builds from the shrunk copy
