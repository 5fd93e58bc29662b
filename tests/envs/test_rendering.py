import mujoco
import pytest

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
