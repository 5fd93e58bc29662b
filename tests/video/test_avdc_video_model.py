from pathlib import Path

import pytest
import torch

from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.video import AVDCUnet, AVDCUnetConfig, AVDCVideoModel
from torchrl_vg.video.avdc_unet import unetmw_keys_and_shapes
from torchrl_vg.modules import PolicyEMA
from torchrl_vg.video.training import load_video_model, sample_clips, save_video_model, train_video_model

TINY = AVDCUnetConfig(
    model_channels=32, channel_mult=(1, 2), num_res_blocks=1, attention_resolutions=(2,), num_head_channels=16,
    text_dim=8, perceiver_depth=1, perceiver_latents=4, perceiver_heads=2, perceiver_dim_head=8, max_text_len=8,
)


def text8(texts):
    """A fixed 8-d 'embedding' per task (tests need no language model)."""
    return torch.stack([torch.full((1, 8), float(len(t) % 7)) for t in texts])


def tiny(**kwargs):
    return AVDCVideoModel(TINY, image_size=16, num_frames=3, text_encoder=text8, **kwargs)


def test_avdc_preset_has_unetmw_names_shapes_and_size():
    net = AVDCUnet()
    assert sum(p.numel() for p in net.parameters()) == 201_087_649
    with open(__file__.replace("test_avdc_video_model.py", "avdc_unetmw_keys.txt")) as f:
        reference = [tuple(line.rstrip("\n").split("\t")) for line in f]
    assert [(k, str(s)) for k, s in unetmw_keys_and_shapes(net)] == reference


def _avdc_format_checkpoint(path, online, ema):
    """A checkpoint laid out as AVDC's trainer writes it (random weights)."""
    buffers = {"betas": torch.rand(100), "alphas_cumprod": torch.rand(100)}
    state = {"initted": torch.tensor([True]), "step": torch.tensor([60000])}
    for prefix, net in (("online_model.", online), ("ema_model.", ema)):
        state.update({f"{prefix}model.{k}": v for k, v in net.state_dict().items()})
        state.update({f"{prefix}{k}": v for k, v in buffers.items()})
    model = {f"model.{k}": v for k, v in online.state_dict().items()} | buffers
    torch.save({"step": 24, "model": model, "opt": {"state": {}, "param_groups": []}, "ema": state, "scaler": None, "version": "0.0"}, path)


@pytest.mark.parametrize("kernel, stride", [(3, 1), (3, 2), (1, 1)])
def test_factorised_conv_is_a_per_frame_conv_then_a_per_pixel_temporal_conv(kernel, stride):
    from torchrl_vg.video.avdc_unet import Conv3d

    torch.manual_seed(0)
    conv = Conv3d(4, 6, kernel, stride=stride)
    if conv.temporal_conv is not None:
        torch.nn.init.normal_(conv.temporal_conv.weight)  # not the identity it starts as
    x = torch.randn(2, 4, 5, 8, 8)  # [B, C, F, H, W]
    frames = torch.stack([conv.spatial_conv(x[:, :, i]) for i in range(x.shape[2])], dim=2)
    if conv.temporal_conv is not None:
        b, c, f, h, w = frames.shape
        seqs = torch.nn.functional.pad(frames.permute(0, 3, 4, 1, 2).reshape(-1, c, f), (1, 1))
        frames = conv.temporal_conv(seqs).reshape(b, h, w, c, f).permute(0, 3, 4, 1, 2)
    torch.testing.assert_close(conv(x), frames, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("part", ["noisy", "start"])
def test_patches_fold_each_frames_pixels_into_channels_and_back(part):
    """With ``patch_size`` 2 the inner UNet sees [B, 2 * 3 * 4, F, H / 2, W / 2]; an inner UNet that
    returns its noisy (or start) channels must give back the noisy frames (or the start frame) exactly."""
    import dataclasses

    net = AVDCUnet(dataclasses.replace(TINY, patch_size=2))
    assert net.downsampling == 4
    seen = []

    def inner(h, t, text):
        seen.append(tuple(h.shape))
        return h[:, :12] if part == "noisy" else h[:, 12:]

    net.unet.forward = inner
    x = torch.randn(2, 3 * 5 + 3, 16, 16)
    out = net(x, torch.tensor([0, 1]), torch.zeros(2, 1, 8))
    assert seen == [(2, 24, 5, 8, 8)]
    want = x[:, :15] if part == "noisy" else x[:, 15:].repeat(1, 5, 1, 1)
    assert torch.equal(out, want)
    with pytest.raises(ValueError, match="patch_size=0"):
        AVDCUnet(dataclasses.replace(TINY, patch_size=0))
    with pytest.raises(ValueError, match="divisible by 4"):
        AVDCVideoModel(dataclasses.replace(TINY, patch_size=2), image_size=18, num_frames=3, text_encoder=text8)


def test_avdc_checkpoint_loader_takes_the_ema_weights(tmp_path):
    online, ema = AVDCUnet(TINY), AVDCUnet(TINY)
    _avdc_format_checkpoint(tmp_path / "model-24.pt", online, ema)
    model = AVDCVideoModel.from_avdc_checkpoint(tmp_path / "model-24.pt", preset=TINY, image_size=16, num_frames=3, text_encoder=text8)
    for (name, ours), theirs in zip(model.net.state_dict().items(), ema.state_dict().values()):
        assert torch.equal(ours, theirs), name
    assert not torch.equal(model.net.unet.out[2].spatial_conv.weight, online.unet.out[2].spatial_conv.weight)


def test_avdc_checkpoint_errors_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="no AVDC checkpoint"):
        AVDCVideoModel.from_avdc_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "bad.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="bad.pt is not a readable checkpoint"):
        AVDCVideoModel.from_avdc_checkpoint(tmp_path / "bad.pt")
    torch.save({"model": {}}, tmp_path / "noema.pt")
    with pytest.raises(ValueError, match="has no 'ema' entry"):
        AVDCVideoModel.from_avdc_checkpoint(tmp_path / "noema.pt")
    torch.save({"ema": {"ema_model.model.unet.out.0.weight": torch.zeros(1)}}, tmp_path / "partial.pt")
    with pytest.raises(ValueError, match="lacks .* UnetMW weights"):
        AVDCVideoModel.from_avdc_checkpoint(tmp_path / "partial.pt", preset=TINY, image_size=16, text_encoder=text8)


def test_generate_interface_and_seeding():
    model = tiny(num_inference_steps=3).eval()
    start = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8)
    a = model.generate(start, ["open the door", "close it"], generator=torch.Generator().manual_seed(0))
    b = model.generate(start, ["open the door", "close it"], generator=torch.Generator().manual_seed(0))
    assert a.shape == (2, 3, 3, 16, 16) and a.dtype == torch.uint8 and torch.equal(a, b)
    assert model.generate(start, ["a", "b"], num_frames=5).shape == (2, 5, 3, 16, 16)
    # fewer frames (a closed-loop replan of the frames left): keyframes of a whole plan, still ending at its last frame
    full = model.generate(start, ["a", "b"], generator=torch.Generator().manual_seed(1))
    for n, frames in ((1, [2]), (2, [1, 2])):
        assert torch.equal(model.generate(start, ["a", "b"], num_frames=n, generator=torch.Generator().manual_seed(1)), full[:, frames])
    with pytest.raises(ValueError, match=r"pixels must be uint8 \[..., 3, 16, 16\]"):
        model.generate(torch.zeros(1, 3, 32, 32, dtype=torch.uint8), ["a"])
    with pytest.raises(ValueError, match="tasks must be a list of 2 strings"):
        model.generate(start, ["only one"])
    with pytest.raises(ValueError, match=r"image_size=\(17, 17\) must be divisible by 2"):
        AVDCVideoModel(TINY, image_size=17, text_encoder=text8)
    with pytest.raises(ValueError, match="preset='big' is unknown"):
        AVDCVideoModel("big")
    with pytest.raises(ValueError, match="prediction_type='epsilon' must be 'v_prediction'"):
        tiny(prediction_type="epsilon")


def _x0_error(model, clip, start, steps):
    """Mean |x0 prediction - x0| (in [-1, 1] units) from noised versions of ``clip`` at ``steps``."""
    x0 = clip.float().div(127.5).sub(1).reshape(1, -1, 16, 16)
    cond, text = start.float().div(255), model.embed_text(["move right"])
    errors = []
    for t in steps:
        step = torch.tensor([t])
        noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(t))
        noisy = model.noise_scheduler.add_noise(x0, noise, step)
        alpha = model.noise_scheduler.alphas_cumprod[t]
        v = model._denoise(noisy, cond, step, text)
        errors.append((alpha.sqrt() * noisy - (1 - alpha).sqrt() * v - x0).abs().mean())
    return torch.stack(errors).mean()


def test_tiny_model_overfits_one_clip():
    torch.manual_seed(0)
    model = tiny(num_inference_steps=20, cond_drop_prob=0.0)
    clip = torch.zeros(1, 3, 3, 16, 16, dtype=torch.uint8)
    for k in range(3):  # a bright square moving right, frame by frame
        clip[0, k, :, 6:10, 2 + 4 * k : 6 + 4 * k] = 255
    start = torch.zeros(1, 3, 16, 16, dtype=torch.uint8)
    g = lambda: torch.Generator().manual_seed(1)  # noqa: E731
    with torch.no_grad():
        before = _x0_error(model.eval(), clip, start, (20, 50, 80))
        sample_before = (model.generate(start, ["move right"], generator=g()).float() - clip.float()).abs().mean()
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(150):  # seen: loss 0.18x, x0 error 0.21x, sample error 0.31x of the start (300 steps at batch 8: 0.12, 0.17, 0.30)
        loss = model.loss(clip.expand(4, -1, -1, -1, -1), start.expand(4, -1, -1, -1), ["move right"] * 4)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert sum(losses[-20:]) < 0.3 * sum(losses[:20])
    model.eval()
    with torch.no_grad():
        after = _x0_error(model, clip, start, (20, 50, 80))
    assert after < 0.3 * before, (before, after)
    # samples approach the clip. (They stay noisy at this budget: the high-noise steps, which
    # sampling starts from, are the last to be learned; see the issue note.)
    sample_after = (model.generate(start, ["move right"], generator=g()).float() - clip.float()).abs().mean()
    assert sample_after < 0.7 * sample_before, (sample_before, sample_after)


def test_first_frame_prob_starts_that_share_of_clips_at_the_reset_frame(tmp_path):
    frames = torch.arange(40, dtype=torch.uint8).view(40, 1, 1, 1).expand(40, 3, 8, 8).contiguous()
    ep = ExpertEpisode(frames, "door-open-v3", "open the door")
    g = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    uniform, _, _ = sample_clips([ep], 400, 3, shift=0, generator=g())
    assert torch.equal(uniform, sample_clips([ep], 400, 3, shift=0, first_frame_prob=0.0, generator=g())[0])
    assert (uniform[:, 0, 0, 0] == 0).float().mean() < 0.1  # a uniform start is rarely the first frame
    always, clips, _ = sample_clips([ep], 50, 3, shift=0, first_frame_prob=1.0, generator=g())
    assert (always == 0).all() and (clips[:, -1] == 39).all()
    half, _, _ = sample_clips([ep], 400, 3, shift=0, first_frame_prob=0.5, generator=g())
    assert 0.4 < (half[:, 0, 0, 0] == 0).float().mean() < 0.65
    with pytest.raises(ValueError, match="first_frame_prob=1.5"):
        train_video_model(tiny(), [ep], steps=1, out_dir=tmp_path, first_frame_prob=1.5, progress=False)


def test_clips_end_at_the_episode_end_and_training_writes_its_outputs(tmp_path):
    frames = torch.arange(12, dtype=torch.uint8).view(12, 1, 1, 1).expand(12, 3, 16, 16).contiguous()
    ep = ExpertEpisode(frames * 20, "door-open-v3", "open the door")
    start, clips, tasks = sample_clips([ep], 16, 3, shift=0, generator=torch.Generator().manual_seed(0))
    assert (clips[:, -1] == 220).all() and (start <= clips[:, 0]).all() and tasks == ["open the door"] * 16
    model = tiny(num_inference_steps=2)
    stats = train_video_model(model, [ep], steps=2, out_dir=tmp_path, batch_size=2, sample_every=1, ckpt_every=2, progress=False)
    assert stats["steps"] == 2
    assert (tmp_path / "generated_vs_real.png").stat().st_size > 0 and len(list((tmp_path / "samples").glob("*.png"))) == 2
    loaded = load_video_model(tmp_path / "video_model.pt", text_encoder=text8, num_inference_steps=2)
    g = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    assert torch.equal(loaded.generate(start[:1], ["a"], generator=g()), loaded.generate(start[:1], ["a"], generator=g()))
    (tmp_path / "junk.pt").write_bytes(b"junk")
    torch.save({"state_dict": {}}, tmp_path / "other.pt")  # another program's checkpoint
    for name, why in (("junk.pt", r"torch cannot read it \(error: [^)]*\)"), ("other.pt", r"it holds a dict with keys \['state_dict'\], not a UNet 'config'")):
        with pytest.raises(ValueError, match=f"not a torchrl_vg video model checkpoint: {why}; give a checkpoint that train_video_model wrote") as err:
            load_video_model(tmp_path / name)
        assert "\n" not in str(err.value) and "delete" not in str(err.value)  # a file the user gave is not called one to delete
    with pytest.raises(FileExistsError, match=r"video_model.pt already exists: pass resume=True"):
        train_video_model(tiny(), [ep], steps=1, out_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match=r"sample_every=0 must be an int >= 1"):
        train_video_model(tiny(), [ep], steps=1, out_dir=tmp_path / "b", sample_every=0, progress=False)


def test_a_resumed_training_ends_with_the_weights_of_an_uninterrupted_one(tmp_path):
    frames = torch.randint(0, 255, (10, 3, 16, 16), dtype=torch.uint8)
    ep = ExpertEpisode(frames, "door-open-v3", "open the door")
    kwargs = dict(batch_size=2, sample_every=100, ckpt_every=100, progress=False)
    torch.manual_seed(0)
    straight = tiny()
    train_video_model(straight, [ep], steps=4, out_dir=tmp_path / "straight", **kwargs)
    torch.manual_seed(0)
    first = tiny()
    train_video_model(first, [ep], steps=2, out_dir=tmp_path / "resumed", **kwargs)
    torch.manual_seed(123)  # a new process: other initial weights and global RNG, all replaced by the checkpoint
    resumed = tiny()
    stats = train_video_model(resumed, [ep], steps=4, out_dir=tmp_path / "resumed", resume=True, **kwargs)
    assert stats["steps"] == 4
    for key, value in straight.state_dict().items():
        assert torch.equal(value, resumed.state_dict()[key]), key
    ema_straight = torch.load(tmp_path / "straight" / "video_model.pt", weights_only=True)["ema"]
    ema_resumed = torch.load(tmp_path / "resumed" / "video_model.pt", weights_only=True)["ema"]
    assert all(torch.allclose(ema_straight[k], ema_resumed[k]) for k in ema_straight)
    other = AVDCVideoModel(TINY, image_size=16, num_frames=2, text_encoder=text8)
    with pytest.raises(ValueError, match="another model"):
        train_video_model(other, [ep], steps=5, out_dir=tmp_path / "resumed", resume=True, **kwargs)
    # the training time adds up over resumes; a run that has used its total budget trains no more
    seconds = torch.load(tmp_path / "resumed" / "video_model.pt", weights_only=True)["train_seconds"]
    assert 0 < seconds <= stats["total_seconds"] and stats["seconds"] < stats["total_seconds"]
    again = train_video_model(tiny(), [ep], steps=8, out_dir=tmp_path / "resumed", resume=True, max_total_seconds=seconds, **kwargs)
    assert again["steps"] == 4 and again["total_seconds"] >= seconds


def _still_denoiser(model):
    """A denoiser that is exact when the diffused x0 is zero: v = alpha_t / sigma_t * x_t, or x0 = 0."""
    alphas = model.noise_scheduler.alphas_cumprod

    def denoise(noisy, cond, t, text, reference=None):
        a = alphas[t].view(-1, 1, 1, 1)
        return a.sqrt() / (1 - a).sqrt() * noisy if model.prediction_type == "v_prediction" else torch.zeros_like(noisy)

    return denoise


@pytest.mark.parametrize("prediction_type", ["v_prediction", "sample"])
def test_residual_model_diffuses_the_differences_from_the_start_frame(tmp_path, prediction_type):
    start = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8)
    still = start.unsqueeze(1).expand(-1, 3, -1, -1, -1)  # a clip where nothing moves
    kwargs = dict(num_inference_steps=5, prediction_type=prediction_type)
    residual, frames = tiny(residual=True, **kwargs), tiny(**kwargs)
    for model in (residual, frames):
        model._denoise = _still_denoiser(model)
    # x0 = 0 is a still clip for the residual model (the start frame, exactly) and mid-grey for the other
    plan = residual.generate(start, ["a", "b"], generator=torch.Generator().manual_seed(0))
    assert (plan.int() - still.int()).abs().max() <= 1
    assert (frames.generate(start, ["a", "b"]).int() - 128).abs().max() <= 1
    assert residual.loss(still, start, ["a", "b"]) < 1e-6 < frames.loss(still, start, ["a", "b"])
    # the per-step diagnostic: exact for the residual model, the copy of the start frame costs nothing here
    assert max(residual.denoising_error(still, start, ["a", "b"], [0, 50, 99]).values()) < 1e-4
    assert min(frames.denoising_error(still, start, ["a", "b"], [0, 50, 99]).values()) > 0.01
    assert AVDCVideoModel.copy_error(still, start) == 0.0
    # the option travels with the checkpoint, and resuming it as a frames model is refused
    ep = ExpertEpisode(torch.randint(0, 255, (6, 3, 16, 16), dtype=torch.uint8), "door-open-v3", "open the door")
    kwargs = dict(batch_size=2, sample_every=100, ckpt_every=100, progress=False)
    train_video_model(tiny(residual=True, prediction_type=prediction_type), [ep], steps=1, out_dir=tmp_path, **kwargs)
    loaded = load_video_model(tmp_path / "video_model.pt", text_encoder=text8)
    assert loaded.residual and loaded.prediction_type == prediction_type
    with pytest.raises(ValueError, match=r"another model \(residual differ"):
        train_video_model(tiny(prediction_type=prediction_type), [ep], steps=2, out_dir=tmp_path, resume=True, **kwargs)


def test_bf16_precision_matches_fp32_and_keeps_float32_weights_and_outputs():
    torch.manual_seed(0)
    model = tiny(precision="fp32").eval()
    # the zero-initialised output convs would make every output 0 in both precisions
    for p in model.parameters():
        p.data.normal_(0, 0.05)
    noisy, cond = torch.randn(2, 9, 16, 16), torch.rand(2, 3, 16, 16)
    step, text = torch.tensor([10, 90]), model.embed_text(["a", "b"])
    with torch.no_grad():
        ref = model._denoise(noisy, cond, step, text)
        model.precision = "bf16"
        out = model._denoise(noisy, cond, step, text)
    assert out.dtype == torch.float32 and all(p.dtype == torch.float32 for p in model.parameters())
    assert not torch.equal(out, ref)  # it did run in bf16 ...
    assert (out - ref).abs().mean() < 0.02 * ref.abs().mean() + 1e-3, (out - ref).abs().mean()  # ... to bf16's precision
    with pytest.raises(ValueError, match="precision='half' is unknown"):
        tiny(precision="half")


def test_compiling_the_unet_in_place_keeps_the_checkpoint_names():
    model = tiny()
    keys = list(model.state_dict())
    model.net.compile()  # what train_video_model(compile=True) does; lazy: nothing is compiled before a call
    assert list(model.state_dict()) == keys


def test_a_save_killed_midway_leaves_the_last_whole_checkpoint(tmp_path, monkeypatch):
    model = tiny()
    path = tmp_path / "video_model.pt"
    save_video_model(model, PolicyEMA(model), torch.optim.Adam(model.parameters()), 3, path)

    def killed(obj, file):  # writes part of the file, then dies
        Path(file).write_bytes(b"half a checkpoint")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", killed)
    with pytest.raises(KeyboardInterrupt):
        save_video_model(model, PolicyEMA(model), torch.optim.Adam(model.parameters()), 4, path)
    monkeypatch.undo()
    assert torch.load(path, weights_only=True)["step"] == 3 and load_video_model(path, text_encoder=text8).num_frames == model.num_frames
