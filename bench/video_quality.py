"""How well a trained video model denoises, per noise level, against copying the start frame.

    python bench/video_quality.py runs/video_model_door_open/video_model.pt [other.pt ...]
        [--demos runs/video_model_door_open/demos] [--clips 16] [--first-frame] [--held-out 2] [--grid docs/plans.png]
        [--precision fp32] [--nearest] [--edit 0.2 0.4] [--ddim-steps 3 25] [--consensus 4 8] [--no-ema] [--grid-scale 2] [--grid-layouts 3]
    python bench/video_quality.py --refined RUN [RUN ...] --held-out 16   # a refining run's video model before and after

For each checkpoint, prints the mean squared error (frames in [-1, 1]) of the frames its network
predicts from demo clips noised to t = 0, 9, 19, 39, 59, 79, 99 (of 100), beside the error of a plan
that repeats the start frame (the same clips, the same noise for every model). At t = 99 a model has
nothing but the start frame and the text: an error above the copy's means it has not yet learned
the layout its plans start from. Clips start at a random frame of a demo, or with ``--first-frame``
at its first (the reset frame every evaluation episode plans from). With ``--held-out N`` it also
records N expert demos from layouts the demos did not have (seed 4242), prints each model's plan
error there (the MSE of its whole sampled plan against the expert's frames from the same first frame,
beside a plan that repeats the start frame), and writes a grid (real frames, then each model's plan)
to ``--grid``. ``--nearest`` adds :class:`~torchrl_vg.video.NearestDemoVideoModel` on the demos (the
nearest demo frame's continuation) to those plans; ``--edit S [S ...]`` adds, for each checkpoint and
strength ``S``, :class:`~torchrl_vg.video.RetrievalEditVideoModel` (that retrieved plan noised to ``S`` of
the schedule and denoised by the checkpoint's model); ``--ddim-steps N [N ...]`` adds each plain checkpoint's
plans at those DDIM step counts; ``--consensus K [K ...]`` adds each plain checkpoint's
:class:`~torchrl_vg.video.ConsensusVideoModel` (the medoid of ``K`` sampled plans). ``--refined RUN`` scores the video model a run refined
(``video.refine_every``: its last checkpoint's weights, written to ``RUN/refined_video_model.pt``) beside the model
it started from. With ``--held-out`` it also prints each plan's progress: for each of its
frames, the fraction of the expert's episode at which the expert's frame nearest to it (in pixels) lies
(the real plan's frames: 1/T, 2/T, ..., 1; copying the start frame: 0), and how many plans end within
the last 10 % of the episode (the door pulled open, for door-open), and the share of its frames that are
nearest to a frame of their own layout's episode among all the held-out episodes' frames (does the plan
follow the layout or is it the same for every layout?). A ``reference_plan`` checkpoint denoises its clips
beside their leave-one-out retrieved plans, and plans beside the retrieved plan (RetrievalEditVideoModel).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

import torchrl_vg

torchrl_vg.setup_headless()  # MUJOCO_GL (egl unless set) before anything imports mujoco; triton before GL
from torchrl_vg.data import load_expert_episodes, record_expert_episodes
from torchrl_vg.media import save_image_grid
from torchrl_vg.video import ConsensusVideoModel, NearestDemoVideoModel, ResizedVideoModel, RetrievalEditVideoModel
from torchrl_vg.video.resized import resize_frames
from torchrl_vg.video.training import LeaveOneOutPlans, episode_keyframes, load_video_model, sample_clips

STEPS = (0, 9, 19, 39, 59, 79, 99)


def main() -> None:  # long: its argument list, then one scoring pass per checkpoint
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs="*", type=Path)
    parser.add_argument("--refined", nargs="*", type=Path, default=[], metavar="RUN",
                        help="runs that refined their video model: score its last refined weights beside the model they started from")
    parser.add_argument("--demos", type=Path, default=None, help="demo folder (default: the first checkpoint's demos/)")
    parser.add_argument("--task", default="door-open-v3")
    parser.add_argument("--clips", type=int, default=16)
    parser.add_argument("--first-frame", action="store_true", help="clips start at the demos' first frame")
    parser.add_argument("--held-out", type=int, default=0)
    parser.add_argument("--grid", type=Path, default=Path("runs/video_quality.png"))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--precision", default="fp32", help="the networks' forward: fp32 (default: the figures of earlier runs) | bf16 | auto")
    parser.add_argument("--nearest", action="store_true", help="also plan by retrieval from the demos (NearestDemoVideoModel)")
    parser.add_argument("--edit", type=float, nargs="*", default=[], metavar="S",
                        help="also plan by editing the retrieved plans with each checkpoint at these strengths (RetrievalEditVideoModel)")
    parser.add_argument("--ddim-steps", type=int, nargs="*", default=[], metavar="N",
                        help="also plan with each checkpoint (not reference_plan ones) at these DDIM step counts, beside its own count (needs --held-out)")
    parser.add_argument("--consensus", type=int, nargs="*", default=[], metavar="K",
                        help="also plan with each checkpoint (not reference_plan ones) as the medoid of K sampled plans (ConsensusVideoModel; needs --held-out)")
    parser.add_argument("--no-ema", action="store_true", help="the checkpoints' trained weights instead of their EMA")
    parser.add_argument("--grid-scale", type=int, default=2, help="the grid's pixels per frame pixel (nearest-neighbour)")
    parser.add_argument("--grid-layouts", type=int, default=None, help="the grid shows the first N held-out layouts (default: all)")
    args = parser.parse_args()
    for run in args.refined:  # the model a run started from, then its refined weights
        base, refined = refined_checkpoint(run)
        args.checkpoints += [c for c in (base, refined) if c not in args.checkpoints]
    if not args.checkpoints:
        parser.error("give checkpoints to score, or --refined RUN")
    if args.ddim_steps and not args.held_out:
        parser.error("--ddim-steps plans on held-out layouts: give --held-out N too")
    if args.consensus and not args.held_out:
        parser.error("--consensus plans on held-out layouts: give --held-out N too")
    if any(k < 3 for k in args.consensus):
        parser.error(f"--consensus {args.consensus}: each K must be >= 3 (plans drawn to take their medoid; of 2, neither is more typical)")
    if any(not 1 <= n <= 100 for n in args.ddim_steps):
        parser.error(f"--ddim-steps {args.ddim_steps}: each count must be in [1, 100] (the schedule's 100 steps)")
    if args.grid_scale < 1:
        parser.error(f"--grid-scale {args.grid_scale}: must be >= 1 (pixels per frame pixel)")
    if args.grid_layouts is not None and not 1 <= args.grid_layouts <= max(args.held_out, 1):
        parser.error(f"--grid-layouts {args.grid_layouts}: must be in [1, --held-out]")
    torch.set_num_threads(args.threads)
    demos = load_expert_episodes(args.demos or args.checkpoints[0].parent / "demos", task=args.task).episodes
    models = [load_video_model(path, precision=args.precision, use_ema=not args.no_ema) for path in args.checkpoints]
    labels = checkpoint_labels(args.checkpoints)
    start, frames, tasks, index = sample_clips(demos, args.clips, models[0].num_frames, shift=0, first_frame_prob=float(args.first_frame),
                                               generator=torch.Generator().manual_seed(0), return_index=True)
    references = LeaveOneOutPlans(demos, models[0].num_frames)(index) if any(m.reference_plan for m in models) else None
    if references is not None:
        print(f"the reference_plan models denoise beside the nearest other demo's plan (copying it: {_mse(references, frames):.4f})")
    print(f"{args.clips} clips of {args.task} from {'their first' if args.first_frame else 'a random'} frame; x0 MSE per noise level (copying the start frame: {models[0].copy_error(frames, start):.4f})")
    print(f"{'checkpoint':<72}" + "".join(f"{'t=' + str(t):>9}" for t in STEPS))
    size = tuple(demos[0].frames.shape[-2:])  # the demos' (the env's) size; a smaller model is scored at its own here
    for path, model in zip(args.checkpoints, models):
        at = (lambda x: x) if model.image_size == size else (lambda x, s=model.image_size: resize_frames(x, s))  # noqa: E731
        errors = model.denoising_error(at(frames), at(start), tasks, STEPS, generator=torch.Generator().manual_seed(1),
                                       reference=references if model.reference_plan else None)
        name = f"{labels[path]}/{path.name} ({'reference ' if model.reference_plan else 'residual ' if model.residual else ''}{model.prediction_type})"
        if model.image_size != size:
            name += f" at {model.image_size[0]} px (copy: {model.copy_error(at(frames), at(start)):.4f})"
        print(f"{name:<72}" + "".join(f"{errors[t]:>9.4f}" for t in STEPS))
    if args.held_out:
        held = record_expert_episodes(args.task, args.held_out, image_size=size, seed=4242, progress=False).episodes
        retrieval = NearestDemoVideoModel(demos, num_frames=models[0].num_frames)
        # a model of another size plans through ResizedVideoModel: its plans are scored at the demos' size like the others
        models = [m if m.image_size == size or m.reference_plan else ResizedVideoModel(m, size) for m in models]
        planners = [(labels[p], RetrievalEditVideoModel(m, retrieval) if getattr(m, "reference_plan", False) else m, {}) for p, m in zip(args.checkpoints, models)]
        planners += [(f"{labels[p]} ({n} DDIM steps)", m, {"num_inference_steps": n})  # plain models: generate() takes the count
                     for n in args.ddim_steps for p, m in zip(args.checkpoints, models) if not getattr(m, "reference_plan", False)]
        planners += [(f"{labels[p]} (medoid of {k} plans)", ConsensusVideoModel(m, samples=k), {})
                     for k in args.consensus for p, m in zip(args.checkpoints, models) if not getattr(m, "reference_plan", False)]
        if args.nearest:
            planners.append(("nearest demo", retrieval, {}))
        for strength in args.edit:
            planners += [(f"{labels[p]} editing the nearest demo (strength {strength:g})", RetrievalEditVideoModel(m, retrieval, strength=strength), {})
                         for p, m in zip(args.checkpoints, models)]
        names = ["copy start", "real plan", *(name for name, *_ in planners)]
        errors, progress, own = ({name: [] for name in names} for _ in range(3))
        rows, pool = [], LayoutPool([ep.frames for ep in held])
        for k, ep in enumerate(held):
            real = episode_keyframes(ep, models[0].num_frames)
            plans = {"copy start": real[:1].expand(real.shape[0] - 1, -1, -1, -1), "real plan": real[1:]}
            plans |= {name: planner.generate(real[:1], [ep.task_text], generator=torch.Generator().manual_seed(0), **options)[0]
                      for name, planner, options in planners}
            for name, plan in plans.items():
                errors[name].append(_mse(plan, real[1:]))
                progress[name].append(plan_progress(plan, ep.frames))
                own[name].append(pool.match(plan, k))
            if args.grid_layouts is None or k < args.grid_layouts:
                rows += [real] + [torch.cat([real[:1], plans[name]]) for name, *_ in planners]
        print(f"plans on {len(held)} held-out layouts from the first frame: MSE vs the expert's frames (in [-1, 1]); progress "
              "(the episode fraction of the expert frame nearest to each plan frame, mean over layouts); plans ending in the last 10 %; "
              "plan frames nearest to a frame of their own layout's episode (among all the held-out episodes' frames):")
        for name in names:
            mean = torch.stack(progress[name]).mean(0)
            done = sum(int(p[-1] >= 0.9) for p in progress[name])
            print(f"  {name:<70}{sum(errors[name]) / len(errors[name]):>9.4f}   " + " ".join(f"{v:.2f}" for v in mean.tolist())
                  + f"   {done}/{len(held)}   {100 * sum(own[name]) / len(own[name]):.0f} %")
        print(f"grid (per held-out layout: real, then {', '.join(name for name, *_ in planners)}): "
              f"{save_image_grid(rows, args.grid, scale=args.grid_scale)}")


def refined_checkpoint(run: Path) -> tuple[Path, Path]:
    """``(the video model checkpoint the run started from, its refined weights as a checkpoint)`` of a run made with
    ``video.refine_every`` (the refined one written to ``run/refined_video_model.pt`` from the run's last checkpoint)."""
    from torchrl_vg.experiment import trained_video_dir
    from torchrl_vg.trainers import checkpoint_folder
    from torchrl_vg.video.refine import save_refined_video_model

    cfg = json.loads((run / "config.json").read_text())
    model = str(cfg["video"]["model"])
    base = trained_video_dir(cfg) / "video_model.pt" if model == "trained" else Path(model)
    folder = checkpoint_folder(run)
    state = None if folder is None else torch.load(folder / "trainer.pt", map_location="cpu", weights_only=True).get("refiner")
    if state is None:
        raise SystemExit(f"{run} holds no refined video model (no checkpoint, or a run without video.refine_every)")
    return base, save_refined_video_model(state, base, run / "refined_video_model.pt")


def checkpoint_labels(paths: list[Path]) -> dict[Path, str]:
    """A name per checkpoint for the tables: its folder's, with as many parent folders as it takes to tell them apart
    (two seeds' caches hold folders of one name; each planner's figures are kept under its name).

    Examples:
        >>> a, b = Path("s2/m/video_model.pt"), Path("s3/m/video_model.pt")
        >>> list(checkpoint_labels([a, b]).values()), list(checkpoint_labels([a]).values())
        (['s2/m', 's3/m'], ['m'])
    """
    for depth in range(1, max(len(p.parts) for p in paths)):
        labels = {p: "/".join(p.parent.parts[-depth:]) for p in paths}
        if len(set(labels.values())) == len(set(paths)):
            return labels
    return {p: str(p.parent / p.stem) for p in paths}  # files of one folder: named by their stems


class LayoutPool:
    """The frames of one episode per layout (uint8 ``[N_i, 3, H, W]`` each), flattened once for :meth:`match`.

    Examples:
        >>> a, b = torch.zeros(4, 3, 2, 2, dtype=torch.uint8), torch.full((4, 3, 2, 2), 200, dtype=torch.uint8)
        >>> LayoutPool([a, b]).match(torch.stack([a[0], b[0]]), 0)
        0.5
    """

    def __init__(self, episodes: list[torch.Tensor]) -> None:
        self.frames = torch.cat(episodes).flatten(1).float()
        self.layout = torch.cat([torch.full((e.shape[0],), i) for i, e in enumerate(episodes)])

    def match(self, plan: torch.Tensor, own: int) -> float:
        """The share of ``plan``'s frames whose nearest pool frame (in pixels) is one of layout ``own``'s: 1 for a
        plan of its own layout, about ``1 / len(episodes)`` for a plan that is the same for every layout."""
        nearest = torch.cdist(plan.flatten(1).float(), self.frames).argmin(1)
        return float((self.layout[nearest] == own).float().mean())


def plan_progress(plan: torch.Tensor, episode: torch.Tensor) -> torch.Tensor:
    """For each frame of ``plan`` (uint8 ``[T, 3, H, W]``), the fraction of ``episode`` (uint8 ``[N, 3, H, W]``, the
    expert's whole episode) at which the episode's frame nearest to it in pixels lies: ``[T]`` in [0, 1].

    Examples:
        >>> episode = torch.arange(5, dtype=torch.uint8).mul(50).view(5, 1, 1, 1).expand(5, 3, 2, 2)
        >>> plan_progress(episode[[0, 2, 4]], episode).tolist()
        [0.0, 0.5, 1.0]
    """
    distance = torch.cdist(plan.flatten(1).float(), episode.flatten(1).float())  # [T, N]
    return distance.argmin(1).float() / max(episode.shape[0] - 1, 1)


def _mse(plan: torch.Tensor, real: torch.Tensor) -> float:
    """Mean squared error of two uint8 frame stacks, scaled to [-1, 1] like the models' frames."""
    return float(((plan.float() - real.float()) / 127.5).square().mean())


if __name__ == "__main__":
    main()
