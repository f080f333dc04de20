"""The paper's experiment on the synthetic world, as the stages a user would type (``depthseg demo``).

synth -> match-raw -> depth (sgbm, ipbasic) -> train-depth (SCADC) -> depth (scadc) -> evaluate-depth ->
train-seg (AdapNet++ RGB; the depth expert on SCADC depth; SSMA RGB + SCADC depth) -> evaluate-seg -> compare ->
summary.json and report.md.

Three presets share that chain: ``quick`` (a tiny world and a few steps: about a minute, for tests), ``default``
(at most ten minutes on two CPU cores) and ``full`` (every depth source, three seeds each, mean +- std). The
split is by drive, and SCADC reads only the training split (less any validation drive), so no frame or drive
that is scored was seen by any network whose output the comparison uses.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from depthseg.pipeline.stages import Stage

#: the shipped configs (the repository's configs/ folder)
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@dataclasses.dataclass(frozen=True)
class DemoPreset:
    """Sizes and budgets of one demo preset.

    Attributes:
        drives, frames_per_drive, size, semantics_every: the synthetic world.
        scadc_steps, rgb_steps, depth_steps, ssma_steps: optimiser steps of each training.
        seg_resize: the scale segmenters train and run at (evaluation is at the labels' full size).
        crop: segmentation training crop ``[h, w]`` of the resized frames. batch: segmentation batch size.
        scadc_size: the size SCADC trains and runs at (whole frames, resized; multiples of 4).
        sources: depth sources that get a depth expert and an SSMA (``scadc`` always).
        seeds: training seeds (every segmenter is trained once per seed).
        examples: frames in the report's qualitative grid.
    """

    drives: int
    frames_per_drive: int
    size: str
    semantics_every: int
    scadc_steps: int
    rgb_steps: int
    depth_steps: int
    ssma_steps: int
    seg_resize: float
    crop: tuple[int, int]
    batch: int
    scadc_size: tuple[int, int]
    sources: tuple[str, ...]
    seeds: tuple[int, ...]
    examples: int = 4


PRESETS = {
    "quick": DemoPreset(drives=6, frames_per_drive=6, size="208x64", semantics_every=1, scadc_steps=12,
                        rgb_steps=12, depth_steps=12, ssma_steps=12, seg_resize=0.5, crop=(32, 104), batch=4,
                        scadc_size=(64, 208), sources=("scadc",), seeds=(0,), examples=2),
    # 397 s on two idle cores; the figures in README.md come from this preset
    "default": DemoPreset(drives=25, frames_per_drive=12, size="414x125", semantics_every=1, scadc_steps=300,
                          rgb_steps=300, depth_steps=300, ssma_steps=300, seg_resize=0.5, crop=(64, 208), batch=8,
                          scadc_size=(128, 416), sources=("scadc",), seeds=(0,)),
    "full": DemoPreset(drives=25, frames_per_drive=12, size="414x125", semantics_every=1, scadc_steps=300,
                       rgb_steps=300, depth_steps=300, ssma_steps=300, seg_resize=0.5, crop=(64, 208), batch=8,
                       scadc_size=(128, 416), sources=("scadc", "ipbasic", "sgbm"), seeds=(0, 1, 2)),
}


def run_name(base: str, seed: int, seeds: tuple[int, ...]) -> str:
    """``adapnet_rgb`` for a one-seed demo, ``adapnet_rgb@1`` (the compare command's seed syntax) otherwise."""
    return base if len(seeds) == 1 else f"{base}@{seed}"


def demo_stages(out: Path, preset: DemoPreset, seed: int, workers: int) -> list[Stage]:
    """The demo's stages for ``preset`` under ``out``."""
    world, data, train, evals = out / "world", out / "rgbd", out / "train", out / "eval"
    w, d = str(world), str(data)
    stages = [
        Stage("synth", ("synth", "--out", w, "--drives", str(preset.drives), "--frames-per-drive",
                        str(preset.frames_per_drive), "--size", preset.size, "--semantics-every",
                        str(preset.semantics_every), "--seed", str(seed), "--workers", str(workers)),
              outputs=(world,), what="a synthetic world in KITTI's layout"),
        Stage("match-raw", ("match-raw", "--semantics", f"{w}/data_semantics", "--raw", f"{w}/raw", "--mapping",
                            f"{w}/devkit/mapping/train_mapping.txt", "--out", d, "--seed", str(seed),
                            "--dense-depth", f"{w}/dense_depth", "--workers", str(workers),
                            # KITTI Depth Completion's folders hold frames 5..n-6 of a drive (none when n < 11)
                            *(("--depth-annotated", f"{w}/data_depth_annotated")
                              if preset.frames_per_drive >= 11 else ())),
              outputs=(data,), after=("synth",), what="KITTI Semantics x KITTI Raw -> RGB-D dataset, split by drive"),
        Stage("depth-sgbm", ("depth", "--data", d, "--source", "sgbm", "--workers", str(workers)),
              outputs=(data / "depth" / "sgbm",), after=("match-raw",), continues=True, what="stereo depth"),
        Stage("depth-ipbasic", ("depth", "--data", d, "--source", "ipbasic", "--workers", str(workers)),
              outputs=(data / "depth" / "ipbasic",), after=("match-raw",), continues=True,
              what="lidar completion"),
    ]
    scadc_run = train / "scadc"
    h, w = preset.scadc_size
    scadc_ckpt = scadc_run / "checkpoints" / "last.pt"
    stages += [
        Stage("train-scadc", ("train-depth", "--config", str(CONFIGS / "scadc_synth.yaml"), f"data.root={d}",
                              f"train.output_dir={scadc_run}", f"train.steps={preset.scadc_steps}",
                              f"train.seed={seed}", f"data.resize=[{h},{w}]", f"data.crop=[{h},{w}]"),
              outputs=(scadc_run,), after=("depth-sgbm", "depth-ipbasic"), training=True, continues=True,
              what="SCADC, CPU preset, on the training drives"),
        # one process: the network runs on torch's own threads (worker processes would each start torch)
        Stage("depth-scadc", ("depth", "--data", d, "--source", f"scadc?checkpoint={scadc_ckpt}", "--workers", "1"),
              outputs=(data / "depth" / "scadc", data / "depth" / "scadc-confidence"), after=("train-scadc",),
              continues=True, what="SCADC depth of every frame"),
        Stage("evaluate-depth", ("evaluate-depth", "--data", d, "--source", "sgbm", "--source", "ipbasic",
                                 "--source", "scadc", "--gt", "dense", "--split", "val", "--overwrite"),
              outputs=(), after=("depth-scadc",), what="depth against full-frame ground truth, lower/upper scene"),
    ]
    evaluations: list[tuple[str, Path]] = []
    for s in preset.seeds:
        rgb = run_name("adapnet_rgb", s, preset.seeds)
        rgb_run = train / rgb
        stages.append(_train_seg(rgb, str(CONFIGS / "adapnet_rgb_synth.yaml"), rgb_run, d, preset,
                                 preset.rgb_steps, s,
                                 after=("match-raw",), what="AdapNet++ on RGB"))
        stages.append(_evaluate_seg(rgb, rgb_run, d, evals / rgb, depth=None))
        evaluations.append((rgb, evals / rgb))
        for source in preset.sources:
            depth_stage = "depth-scadc" if source == "scadc" else f"depth-{source}"
            expert = run_name(f"adapnet_{source}", s, preset.seeds)
            fused = run_name(f"ssma_{source}", s, preset.seeds)
            expert_run, fused_run = train / expert, train / fused
            stages.append(_train_seg(expert, str(CONFIGS / "adapnet_depth_synth.yaml"), expert_run, d, preset,
                                     preset.depth_steps, s, after=(depth_stage,), depth=source,
                                     what=f"the depth expert on {source} depth"))
            stages.append(_train_seg(
                fused, str(CONFIGS / "ssma_synth.yaml"), fused_run, d, preset, preset.ssma_steps, s,
                after=(f"train-{rgb}", f"train-{expert}"), depth=source,
                extra=(f"fusion.rgb_checkpoint={rgb_run / 'checkpoints' / 'best.pt'}",
                       f"fusion.depth_checkpoint={expert_run / 'checkpoints' / 'best.pt'}"),
                what=f"SSMA, RGB + {source} depth, experts frozen"))
            stages.append(_evaluate_seg(fused, fused_run, d, evals / fused, depth=source))
            evaluations.append((fused, evals / fused))
    compare = ["compare", "--out", str(out / "report"), "--baseline", "adapnet_rgb", "--examples",
               str(preset.examples), "--overwrite"]
    for name, folder in evaluations:
        compare += ["--eval", f"{name}={folder}"]
    stages.append(Stage("compare", tuple(compare), outputs=(out / "report",),
                        after=tuple(f"evaluate-{n}" for n, _ in evaluations),
                        what="the comparison: tables, per-class IoU, confusion matrices, examples"))
    return stages


def _train_seg(name: str, config: str, run: Path, data: str, preset: DemoPreset, steps: int, seed: int,
               after: tuple[str, ...], what: str, depth: str | None = None, extra: tuple[str, ...] = ()) -> Stage:
    h, w = preset.crop
    argv = ["train-seg", "--config", config, f"data.root={data}", f"train.output_dir={run}",
            f"train.steps={steps}", f"train.seed={seed}", f"train.batch_size={preset.batch}",
            f"augment.resize={preset.seg_resize}", f"augment.crop=[{h},{w}]",
            "augment.val_size=[0,0]", f"train.val_every={steps}", f"train.checkpoint_every={steps}"]
    if depth:
        argv.append(f"data.depth_source={depth}")
    return Stage(f"train-{name}", (*argv, *extra), outputs=(run,), after=after, training=True, continues=True,
                 what=what)


def _evaluate_seg(name: str, run: Path, data: str, out: Path, depth: str | None) -> Stage:
    argv = ["evaluate-seg", "--checkpoint", str(run / "checkpoints" / "best.pt"), "--data", data, "--split",
            "val", "--out", str(out), "--save-predictions", "--overwrite"]
    if depth:
        argv += ["--depth", depth]
    return Stage(f"evaluate-{name}", tuple(argv), outputs=(out,), after=(f"train-{name}",),
                 what=f"mIoU of {name} on the validation drives")
