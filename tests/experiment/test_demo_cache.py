from types import SimpleNamespace

import torchrl_vg.experiment.demo_cache as demo_cache
from torchrl_vg.experiment import demo_episodes

CFG = {"env": {"task": "door-open-v3", "image_size": 16, "camera": "corner"}, "demos": {"n_episodes": 2, "max_episode_steps": 50},
       "run": {"seed": 4}}


def test_demos_are_recorded_once_into_their_folder_never_from_a_partial_one(tmp_path, monkeypatch):
    calls = []

    def record(task, n, *, out_dir, seed, **kwargs):  # what record_expert_episodes leaves: one file per episode
        calls.append((task, n, seed, out_dir.name))
        assert not any(out_dir.glob("*")) if out_dir.exists() else True  # a killed recording's leftovers are gone
        out_dir.mkdir(parents=True, exist_ok=True)
        for i in range(n):
            (out_dir / f"episode_{i}.npz").write_bytes(b"x")
        return SimpleNamespace(episodes=[f"ep{i}" for i in range(n)])

    monkeypatch.setattr(demo_cache, "record_expert_episodes", record)
    monkeypatch.setattr(demo_cache, "load_expert_episodes", lambda folder, task: SimpleNamespace(episodes=sorted(p.name for p in folder.glob("*.npz"))))
    (tmp_path / "demos.partial").mkdir()
    (tmp_path / "demos.partial" / "episode_9.npz").write_bytes(b"killed")
    assert demo_episodes(CFG, tmp_path / "demos") == ["ep0", "ep1"]
    assert calls == [("door-open-v3", 2, 4, "demos.partial")] and not (tmp_path / "demos.partial").exists()
    assert demo_episodes(CFG, tmp_path / "demos") == ["episode_0.npz", "episode_1.npz"] and len(calls) == 1  # read back

    other = tmp_path / "model"  # a folder holding other files (a video model's): the demos move in beside them
    other.mkdir()
    (other / "video_model.pt").write_bytes(b"")
    demo_episodes(CFG, other)
    assert sorted(p.name for p in other.iterdir()) == ["episode_0.npz", "episode_1.npz", "video_model.pt"]
