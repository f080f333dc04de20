"""Run the paper's experiment end to end on a synthetic world, with the same commands a user runs on KITTI:

  synth -> match-raw -> depth sgbm, ipbasic -> train-depth (SCADC) -> depth scadc -> evaluate-depth ->
  train-seg (AdapNet++ RGB, the compute-matched RGB control, the depth expert, SSMA RGB + SCADC depth, the
  shuffled-depth control) -> evaluate-seg (test drives) -> compare (fixed classes, paired bootstrap intervals)

Everything goes under --out (default runs/demo): report.md with its figures, summary.json, one evaluation folder
per model in eval/<model>/, the dataset in rgbd/ and the trainings in train/. Each stage prints the command it
runs and its seconds. A rerun continues where a stopped one ended (finished stages are skipped, an interrupted
training resumes); --overwrite starts again.

Presets: default (AdapNet++ RGB, SSMA + SCADC depth and two controls: the compute-matched RGB model and SSMA on
SCADC depth of another drive's frame; scored on the test drives with bootstrap intervals), --quick (a smoke test
of the chain: its scores mean nothing), --full (SCADC, IP-Basic and SGBM depth, three seeds each, every control,
learning curves; its measured time is in the README with its results, as the default's is).
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING

from depthseg.errors import DepthsegError
from depthseg.geometry.image_size import SIZE_HELP
from depthseg.io.atomic import atomic_write_json

if TYPE_CHECKING:
    from depthseg.pipeline.summary import Summary

HELP = "run the paper's experiment on a synthetic world: depth, SCADC, segmenters, comparison report"
MARKER = "demo.json"  # marks a folder the demo wrote, the only kind --overwrite replaces


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="demo folder (default runs/demo)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="a tiny world and a few steps (about a minute)")
    size.add_argument("--full", action="store_true", help="every depth source, three seeds each, with the controls")
    p.add_argument("--drives", type=int, default=None, help="synthetic drives (default: the preset's)")
    p.add_argument("--frames-per-drive", type=int, default=None, help="frames a drive (default: the preset's)")
    p.add_argument("--size", default=None, metavar="WxH",
                   help=f"image size of the synthetic world, {SIZE_HELP} (default: the preset's, 414x125; --quick "
                        f"208x64)")
    p.add_argument("--seed", type=int, default=0, help="seed of the world, the split and the trainings (default 0)")
    p.add_argument("--workers", type=int, default=2, help="worker processes for the heavy steps (default 2)")
    p.add_argument("--overwrite", action="store_true", help="start again: replace an existing demo folder")
    p.add_argument("--report-only", action="store_true",
                   help="run no stage: write summary.json and report.md again from a finished demo's outputs "
                        "(every stage must be done; e.g. after an update of the report's code)")


def _preset(args: argparse.Namespace):
    from depthseg.pipeline.demo import PRESETS

    name = "quick" if args.quick else "full" if args.full else "default"
    preset = PRESETS[name]
    changes = {k: v for k, v in (("drives", args.drives), ("frames_per_drive", args.frames_per_drive),
                                 ("size", args.size)) if v is not None}
    if name == "full":
        preset = dataclasses.replace(preset, seeds=tuple(args.seed + i for i in range(len(preset.seeds))))
    else:
        preset = dataclasses.replace(preset, seeds=(args.seed,))
    return name, dataclasses.replace(preset, **changes)


def _prepare(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise DepthsegError(f"{out}: demo path exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not (out / MARKER).is_file():
            raise DepthsegError(f"{out}: not a demo folder (no {MARKER}); refusing to use or replace it")
        if overwrite:
            print(f"--overwrite: removing the earlier demo in {out}", flush=True)
            shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def run(args: argparse.Namespace) -> int:
    from depthseg.cli import resolved_config
    from depthseg.cli.runners import stage_runner
    from depthseg.pipeline.demo import demo_stages
    from depthseg.pipeline.stages import Pipeline

    if args.workers < 1:
        raise DepthsegError(f"--workers must be at least 1, got {args.workers}")
    name, preset = _preset(args)
    out: Path = args.out
    if args.report_only and args.overwrite:
        raise DepthsegError("--report-only rewrites the report of a finished demo; it does not combine with "
                            "--overwrite")
    if not args.report_only:
        _prepare(out, args.overwrite)
    stages = demo_stages(out, preset, args.seed, args.workers)
    if args.report_only:
        pipeline = Pipeline(stages, out / "stages", "demo", resolved_config)
        missing = [s.name for s in stages if getattr(pipeline.record(s), "status", None) != "done"]
        if not (out / MARKER).is_file() or missing:
            raise DepthsegError(f"{out}: --report-only needs a finished demo of these settings; not done: "
                                f"{', '.join(missing) or 'the whole demo (no demo.json)'}")
        _summarise(out, name, preset, args.seed, pipeline.seconds())
        print(f"wrote {out / 'report.md'}, {out / 'summary.json'} from the finished stages' outputs")
        return 0
    atomic_write_json(out / MARKER, {"command": "depthseg demo", "preset": name,
                                     "preset_values": dataclasses.asdict(preset),
                                     "stages": [["depthseg", *s.command()] for s in stages]})
    pipeline = Pipeline(stages, out / "stages", "demo", resolved_config)
    t0 = time.perf_counter()
    pipeline.run(stage_runner())
    seconds = pipeline.seconds()
    summary = _summarise(out, name, preset, args.seed, seconds)
    _print_table(summary)
    print(f"\ndemo finished in {time.perf_counter() - t0:.0f} s (all stages: {summary['seconds']['total']:.0f} s): "
          f"{out / 'report.md'}, {out / 'summary.json'}", flush=True)
    return 0


def _summarise(out: Path, name: str, preset, seed: int, seconds: dict[str, float]) -> Summary:
    """Build and write ``summary.json`` and ``report.md`` of a finished demo; returns the summary."""
    from depthseg.data.layout import DatasetLayout
    from depthseg.pipeline.demo import SCORED_SPLIT, TUNING_SPLIT, scored_models
    from depthseg.pipeline.summary import build_summary, write_summary

    layout = DatasetLayout(out / "rgbd")
    world = {"drives": preset.drives, "frames_per_drive": preset.frames_per_drive, "size": preset.size,
             "semantics_every": preset.semantics_every, "ratio": preset.ratio,
             "train_frames": len(layout.read_split("train")), "val_frames": len(layout.read_split(TUNING_SPLIT)),
             "test_frames": len(layout.read_split(SCORED_SPLIT))}
    budget = {"scadc": preset.scadc_steps, "adapnet_rgb": preset.rgb_steps, "depth expert": preset.depth_steps,
              "ssma fusion": preset.ssma_steps, "adapnet_rgb_matched": preset.rgb_steps + preset.ssma_steps}
    trainings = {model: runs for model, _, runs in scored_models(preset)}
    scadc_targets = _scadc_targets(out / "train" / "scadc" / "checkpoints" / "last.pt")
    if preset.crossfit:
        notes = [f"SCADC depth is cross-fitted: each training frame's depth comes from a SCADC trained without its "
                 f"drive ({preset.crossfit} drive folds of the training drives); val and test frames' from the "
                 f"SCADC of all training drives."]
    else:
        notes = ["SCADC depth of the training frames is in-sample (SCADC trained on those frames); the scored "
                 "frames' is not (their drives are held out of SCADC's training). `--full` cross-fits it."]
    notes.append("Plateau not measured in this preset: the segmenters' budgets were not shown to be converged "
                 "(`--full` runs the learning curves), so the comparison may be under-trained.")
    curves = _curves(out, preset)
    if curves:
        notes = notes[:1]  # the curves say whether the budget plateaued
    summary = build_summary(out, preset=name, seed=seed, seeds=preset.seeds, world=world, budget=budget,
                            trainings=trainings, seconds=seconds, scadc_targets=scadc_targets,
                            split=SCORED_SPLIT, tuning_split=TUNING_SPLIT, notes=notes, curves=curves)
    write_summary(out, summary)
    return summary


def _curves(out: Path, preset) -> dict | None:
    """The learning curves of a preset that has them (the first seed's runs), with their figure."""
    from depthseg.pipeline.demo import curve_points, run_name
    from depthseg.pipeline.summary import build_curves, curve_figure

    if not preset.curve:
        return None
    evals, first = out / "eval", preset.seeds[0]
    main = {"adapnet_rgb": preset.rgb_steps, "ssma_scadc": preset.rgb_steps + preset.depth_steps + preset.ssma_steps}
    points = {m: [(steps, evals / run_name(m, first, preset.seeds))] for m, steps in main.items()}
    for _, prefix, steps in curve_points(preset):
        points["adapnet_rgb"].append((steps["adapnet_rgb"], evals / f"{prefix}adapnet_rgb"))
        points["ssma_scadc"].append((sum(steps.values()), evals / f"{prefix}ssma_scadc"))
    curves = build_curves(out, points)
    curve_figure(curves, out / "learning_curve.png")
    return curves


def _scadc_targets(checkpoint: Path) -> str:
    """``data.target`` of the SCADC checkpoint the run trained (what its loss saw)."""
    import torch

    state = torch.load(checkpoint, map_location="cpu", weights_only=True)
    return str(state["config"]["data"]["target"])


def _print_table(summary: Summary) -> None:
    print(f"\nmodel                 depth          mIoU   upper   lower  ({summary['split']} drives, fixed class "
          f"lists, percent)")
    for model, m in summary["models"].items():
        def p(v):
            return "    -" if v is None else f"{100 * v:6.2f}"

        print(f"{model:<21} {(m['depth'] or 'none'):<13} {p(m['miou'])} {p(m['miou_upper'])} {p(m['miou_lower'])}")
    for v in summary["verdicts"]:
        print(v)
