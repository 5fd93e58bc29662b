import pytest
import torch
from torchrl.data import Bounded

from torchrl_vg.baselines import make_baseline
from torchrl_vg.experiment import make_policy

SPEC = Bounded(-1.0, 1.0, shape=(4,))


@pytest.mark.parametrize(("baseline", "kind"), [("dp_gcbc", "diffusion"), ("dp_bc", "diffusion"), ("gcbc", "mlp"), ("bc", "mlp")])
def test_the_baselines_are_the_policy_factory_s_networks(baseline, kind):
    torch.manual_seed(0)
    ours = make_policy(SPEC, kind=kind, image_size=16, horizon=8, n_action_steps=4, goal_conditioned=baseline.endswith("gcbc"))
    torch.manual_seed(0)
    theirs = make_baseline(baseline, SPEC, image_size=16, horizon=8, n_action_steps=4)
    assert type(ours.actor) is type(theirs.actor) and type(ours.env_policy) is type(theirs.env_policy)
    a, b = ours.actor.state_dict(), theirs.actor.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)  # same seed, same weights


def test_config_section_keywords_and_refusals():
    section = {"kind": "diffusion", "preset": "small", "horizon": 8, "n_action_steps": 4, "num_inference_steps": 3, "goal_size": 8,
               "goal_augment": "blur+noise", "goal_augment_p": 0.25, "timestep_spacing": "leading"}
    policy = make_policy(SPEC, image_size=16, **section)  # the configs' policy section, as it is
    assert (policy.actor.horizon, policy.actor.n_action_steps, policy.actor.goal_size, policy.ema.module.timestep_spacing) == (8, 4, 8, "leading")
    assert policy.loss.goal_augment.kinds == ("blur", "noise") and policy.loss.goal_augment.p == 0.25
    assert make_policy(SPEC, image_size=16, goal_augment="none").loss.goal_augment is None
    assert policy.ema.module is not policy.actor  # the EMA's copy acts
    with pytest.raises(ValueError, match="policy.goal_size=8 is an option of the diffusion actor"):
        make_policy(SPEC, image_size=16, kind="mlp", goal_size=8)
    assert make_policy(SPEC, image_size=16, kind="mlp", timestep_spacing="leading").actor is not None  # no sampler: not read
    with pytest.raises(ValueError, match="policy.kind='transformer' must be 'diffusion' or 'mlp'"):
        make_policy(SPEC, image_size=16, kind="transformer")
    with pytest.raises(ValueError, match="policy.preset='huge' is unknown"):
        make_policy(SPEC, image_size=16, preset="huge")
