import pytest

from torchrl_vg.config import apply_overrides

BASE = {"env": {"task": "door-open-v3", "image_size": 128}, "run": {"seed": 0}}


def test_overrides_parse_yaml_values():
    out = apply_overrides(BASE, ["env.image_size=64", "run.seed=3", "env.task=handle-press-v3"])
    assert out == {"env": {"task": "handle-press-v3", "image_size": 64}, "run": {"seed": 3}}
    assert BASE["env"]["image_size"] == 128  # the original is not changed


@pytest.mark.parametrize(
    "word, match",
    [
        ("env.image_size", "must look like section.key=value"),
        ("image_size=64", "one section and one key"),
        ("model.size=3", "unknown section 'model'"),
        ("env.size=3", "unknown key 'size' in 'env'"),
    ],
)
def test_bad_overrides_are_named(word, match):
    with pytest.raises(ValueError, match=match):
        apply_overrides(BASE, [word])
