from pathlib import Path

import torch

import torchrl_vg


def test_train_compile_compiles_the_trained_networks_not_the_acting_copy(tmp_path, monkeypatch):
    from torchrl_vg.experiment import load_run_config, make_experiment

    compiled = []
    original = torch.nn.Module.compile

    def eager_compile(self, *args, **kwargs):  # the plumbing, without inductor's minutes: the "eager" backend
        compiled.append(self)
        original(self, backend="eager")

    monkeypatch.setattr(torch.nn.Module, "compile", eager_compile)
    config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"
    x = make_experiment(load_run_config(config, ["preset=smoke", "train.compile=true", f"out_dir={tmp_path}"]))
    try:
        actor, acting = x.policy.actor, x.policy.ema.module
        assert {id(m) for m in compiled} == {id(actor.obs_encoder), id(actor.goal_encoder), id(actor.unet)}
        assert all(m._compiled_call_impl is None for m in acting.modules())  # the EMA copy acts eagerly
        names = list(actor.state_dict())
        x.trainer.bootstrap()
        loss = x.trainer.update()["loss"]
        assert torch.isfinite(torch.tensor(loss)) and list(actor.state_dict()) == names  # checkpoints keep their names
    finally:
        x.shutdown()
    # eager by default (the small preset's figures were measured so, and a run started before the key resumes as it ran);
    # the paper preset compiles where it can
    for preset, value in (("small", False), ("smoke", False), ("paper", "auto")):
        assert load_run_config(config, [f"preset={preset}", f"out_dir={tmp_path / preset}"])["train"]["compile"] == value
