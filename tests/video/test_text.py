import pytest
import torch

from torchrl_vg.video import CLIPTextEncoder, MiniLMTextEncoder


def test_minilm_offline_embeddings_are_cached_and_distinct():
    enc = MiniLMTextEncoder()
    a = enc(["open the door", "close the door", "open the door"])
    assert a.shape == (3, 1, 384) and torch.equal(a[0], a[2]) and not torch.allclose(a[0], a[1])
    assert len(enc._cache) == 2
    with pytest.raises(TypeError, match="list of task strings"):
        enc("open the door")


def test_clip_needs_local_weights(tmp_path):
    with pytest.raises(FileNotFoundError, match="never downloads weights"):
        CLIPTextEncoder(tmp_path / "clip-vit-base-patch32")
