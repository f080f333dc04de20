"""The paper's experiment on the synthetic world, as the stages a user would type (``depthseg demo``).

synth -> match-raw (train / val / test by drive) -> depth (sgbm, ipbasic) -> train-depth (SCADC on lidar ground
truth, the KITTI way) -> depth (scadc; shuffle:scadc for the control) -> evaluate-depth (val, test) -> train-seg
(AdapNet++ RGB; the compute-matched RGB control; the depth expert on SCADC depth; SSMA RGB + SCADC depth; the
shuffled-depth control's expert and SSMA) -> evaluate-seg (test) -> compare (fixed class list, paired bootstrap
over the test drives) -> summary.json and report.md.

Three presets share that chain: ``quick`` (a tiny world and a few steps, for tests), ``default`` and ``full``
(every depth source, three seeds each). Splits are by drive: SCADC and every segmenter train on the training
drives only, every choice (presets, learning rates, steps) is made on ``val``, and only ``test`` is scored. SCADC
depth of the training frames is in-sample (SCADC trained on those frames); the report says so.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from depthseg.configs import shipped_config
from depthseg.depth.registry import source_argv
from depthseg.geometry.image_size import parse_size
from depthseg.pipeline.stages import Stage


@dataclasses.dataclass(frozen=True)
class DemoPreset:
    """Sizes and budgets of one demo preset.

    Every size is ``WIDTHxHEIGHT`` (:mod:`depthseg.geometry.image_size`), as ``--size`` is; the stages turn it into the
    ``[H, W]`` lists of the training configs.

    Attributes:
        drives, frames_per_drive, size, semantics_every: the synthetic world (``size`` its images', WxH).
        ratio: match-raw's ``TRAIN:VAL:TEST`` (drive-disjoint splits; choices are made on val, scores on test).
        scadc_steps, rgb_steps, depth_steps, ssma_steps: optimiser steps of each training (the compute-matched
            RGB control gets ``rgb_steps + ssma_steps``, the steps of the SSMA chain's RGB path).
        seg_resize: the scale segmenters train and run at (evaluation is at the labels' full size).
        crop: segmentation training crop of the resized frames, WxH. batch: segmentation batch size.
        scadc_size: the size SCADC trains and runs at, WxH (whole frames, resized; multiples of 4).
        sources: depth sources that get a depth expert and an SSMA (``scadc`` always).
        seeds: training seeds (every segmenter is trained once per seed).
        controls: the controls trained for every seed: ``adapnet_rgb_matched`` (RGB, the SSMA chain's RGB-path
            steps), ``ssma_shuffled`` (SSMA on SCADC depth of another drive's frame), ``ssma_rgb2`` (SSMA of two
            RGB experts of different seeds: capacity and ensembling, no depth).
        crossfit: drive folds of the training drives for cross-fitted SCADC depth (each training frame's depth from
            a SCADC that did not train on its drive; val and test frames from the SCADC of all training drives);
            0 = in-sample depth for the training frames.
        bootstrap: resamples of the paired bootstrap over the scored drives.
        curve: budget factors of the learning curves (AdapNet++ RGB and SSMA + SCADC, the first seed, every
            segmenter training's steps times the factor; the factor 1 is the main run); empty = none.
        examples: frames in the report's qualitative grid.
    """

    drives: int
    frames_per_drive: int
    size: str
    semantics_every: int
    ratio: str
    scadc_steps: int
    rgb_steps: int
    depth_steps: int
    ssma_steps: int
    seg_resize: float
    crop: str
    batch: int
    scadc_size: str
    sources: tuple[str, ...]
    seeds: tuple[int, ...]
    controls: tuple[str, ...] = ("adapnet_rgb_matched", "ssma_shuffled")
    crossfit: int = 0
    bootstrap: int = 1000
    curve: tuple[float, ...] = ()
    examples: int = 4

    def __post_init__(self) -> None:  # sizes checked (and written WxH) before any stage runs
        object.__setattr__(self, "size", str(parse_size(self.size, "--size", minimum=16)))
        object.__setattr__(self, "crop", str(parse_size(self.crop, "demo preset crop")))
        object.__setattr__(self, "scadc_size", str(parse_size(self.scadc_size, "demo preset scadc_size", multiple=4)))


ALL_CONTROLS = ("adapnet_rgb_matched", "ssma_shuffled", "ssma_rgb2")
_WORLD = dict(drives=34, frames_per_drive=12, size="414x125", semantics_every=1, ratio="22:4:8")
_BUDGET = dict(scadc_steps=300, rgb_steps=600, depth_steps=600, ssma_steps=300, seg_resize=0.5, crop="208x64",
               batch=8, scadc_size="416x128")
PRESETS = {
    "quick": DemoPreset(drives=8, frames_per_drive=6, size="208x64", semantics_every=1, ratio="4:2:2",
                        scadc_steps=12, rgb_steps=12, depth_steps=12, ssma_steps=12, seg_resize=0.5, crop="104x32",
                        batch=4, scadc_size="208x64", sources=("scadc",), seeds=(0,), controls=ALL_CONTROLS,
                        crossfit=2, bootstrap=200, curve=(0.5, 1.0), examples=2),
    "default": DemoPreset(**_WORLD, **_BUDGET, sources=("scadc",), seeds=(0,)),
    "full": DemoPreset(**_WORLD, **_BUDGET, sources=("scadc", "ipbasic", "sgbm"), seeds=(0, 1, 2),
                       controls=ALL_CONTROLS, crossfit=2, curve=(0.25, 0.5, 1.0, 2.0)),
}
SCORED_SPLIT = "test"
TUNING_SPLIT = "val"
SECOND_RGB_SEED = 1000  # the second RGB expert of ssma_rgb2 trains with seed + this


def run_name(base: str, seed: int, seeds: tuple[int, ...]) -> str:
    """``adapnet_rgb`` for a one-seed demo, ``adapnet_rgb@1`` (the compare command's seed syntax) otherwise."""
    return base if len(seeds) == 1 else f"{base}@{seed}"


def depth_folders(preset: DemoPreset) -> dict[str, str]:
    """Source -> the ``depth/`` folder its segmenters read (``scadc-xfit`` when cross-fitted), and ``shuffled`` ->
    the control's folder."""
    folders = {s: s for s in preset.sources}
    folders["scadc"] = "scadc-xfit" if preset.crossfit else "scadc"
    folders["shuffled"] = f"shuffle-{folders['scadc']}"
    return folders


def scored_models(preset: DemoPreset) -> list[tuple[str, str | None, dict[str, int]]]:
    """``(model, depth folder, {training: steps})`` of every scored model, seed-free names, in report order."""
    rgb, dep, fus = preset.rgb_steps, preset.depth_steps, preset.ssma_steps
    folders = depth_folders(preset)
    models: list[tuple[str, str | None, dict[str, int]]] = [("adapnet_rgb", None, {"adapnet_rgb": rgb})]
    if "adapnet_rgb_matched" in preset.controls:
        models.append(("adapnet_rgb_matched", None, {"adapnet_rgb_matched": rgb + fus}))
    for source in preset.sources:
        models.append((f"adapnet_{source}", folders[source], {f"adapnet_{source}": dep}))
        models.append((f"ssma_{source}", folders[source], {"adapnet_rgb": rgb, f"adapnet_{source}": dep,
                                                            f"ssma_{source}": fus}))
    if "ssma_shuffled" in preset.controls:
        models.append(("ssma_shuffled", folders["shuffled"], {"adapnet_rgb": rgb, "adapnet_shuffled": dep,
                                                               "ssma_shuffled": fus}))
    if "ssma_rgb2" in preset.controls:
        models.append(("ssma_rgb2", None, {"adapnet_rgb": rgb, "adapnet_rgb_second": rgb, "ssma_rgb2": fus}))
    return models


def curve_points(preset: DemoPreset) -> list[tuple[float, str, dict[str, int]]]:
    """``(factor, run prefix, {training: steps})`` of every learning-curve point other than the main run (factor
    1): the trainings of AdapNet++ RGB and of the SSMA + SCADC chain with every budget times the factor."""
    points = []
    for f in preset.curve:
        if f == 1.0:
            continue
        rgb, dep, fus = (max(1, round(f * n)) for n in (preset.rgb_steps, preset.depth_steps, preset.ssma_steps))
        points.append((f, f"curve{rgb}_", {"adapnet_rgb": rgb, "adapnet_scadc": dep, "ssma_scadc": fus}))
    return points


def comparison_pairs(preset: DemoPreset) -> list[tuple[str, str]]:
    """The claims the report tests: SSMA + SCADC against each other model, and against SSMA on the other
    sources."""
    names = [m for m, _, _ in scored_models(preset)]
    pairs = [("ssma_scadc", m) for m in names if m != "ssma_scadc" and not m.startswith("ssma_")]
    pairs += [("ssma_scadc", m) for m in names if m.startswith("ssma_") and m != "ssma_scadc"]
    return pairs


def _scadc_stages(out: Path, preset: DemoPreset, seed: int) -> list[Stage]:
    """SCADC trained on the training drives (and, cross-fitted, once a fold), its depth, the shuffled control's."""
    data, train = out / "rgbd", out / "train"
    d = str(data)
    h, w = parse_size(preset.scadc_size).hw

    def training(name: str, run: Path, *extra: str, what: str) -> Stage:
        return Stage(name, ("train-depth", "--config", str(shipped_config("scadc_synth.yaml")), f"data.root={d}",
                            f"train.output_dir={run}", f"train.steps={preset.scadc_steps}", f"train.seed={seed}",
                            f"data.resize=[{h},{w}]", f"data.crop=[{h},{w}]", f"data.val_split={TUNING_SPLIT}",
                            *extra),
                     outputs=(run,), after=("depth-sgbm", "depth-ipbasic"), training=True, continues=True, what=what)

    def depth(name: str, run: Path, folder: str, *extra: str, what: str, after: tuple[str, ...]) -> Stage:
        ckpt = run / "checkpoints" / "last.pt"
        # one process: the network runs on torch's own threads (worker processes would each start torch)
        return Stage(name, ("depth", "--data", d, *source_argv("scadc", checkpoint=str(ckpt), name=folder),
                            "--workers", "1", *extra),
                     outputs=(data / "depth" / folder, data / "depth" / f"{folder}-confidence"), after=after,
                     continues=True, what=what)

    stages = [training("train-scadc", train / "scadc",
                       what="SCADC, CPU preset, on the training drives, lidar ground truth as targets (the KITTI way)"),
              depth("depth-scadc", train / "scadc", "scadc", what="SCADC depth of every frame",
                    after=("train-scadc",))]
    folders = depth_folders(preset)
    if preset.crossfit:
        picks = []
        for k in range(preset.crossfit):
            run = train / f"scadc-fold{k}"
            stages.append(training(f"train-scadc-fold{k}", run, f"data.train_split=fold_{k}/train",
                                   what=f"SCADC of the training drives outside fold {k} (cross-fitting)"))
            stages.append(depth(f"depth-scadc-fold{k}", run, f"scadc-fold{k}", "--split", f"fold_{k}/val",
                                what=f"SCADC depth of fold {k}'s training frames from the SCADC that never saw "
                                     f"their drives", after=(f"train-scadc-fold{k}",)))
            picks.append(f"scadc-fold{k}")
        stages.append(Stage("depth-scadc-xfit", (
            "depth", "--data", d, "--source", f"pick:{','.join(picks)},scadc,name={folders['scadc']}"),
            outputs=(data / "depth" / folders["scadc"], data / "depth" / f"{folders['scadc']}-confidence"),
            after=("depth-scadc", *(f"depth-scadc-fold{k}" for k in range(preset.crossfit))), continues=True,
            what="cross-fitted SCADC depth: training frames out of fold, val and test from the full SCADC"))
    if "ssma_shuffled" in preset.controls:
        stages.append(Stage("depth-shuffled", ("depth", "--data", d, "--source", f"shuffle:{folders['scadc']}"),
                            outputs=(data / "depth" / folders["shuffled"],), after=(_depth_stage(preset, "scadc"),),
                            continues=True,
                            what="the control's depth: each frame takes SCADC depth of another drive's frame"))
    return stages


def _depth_stage(preset: DemoPreset, source: str) -> str:
    """The stage that writes the folder the segmenters of ``source`` read."""
    if source == "shuffled":
        return "depth-shuffled"
    if source == "scadc":
        return "depth-scadc-xfit" if preset.crossfit else "depth-scadc"
    return f"depth-{source}"


def demo_stages(out: Path, preset: DemoPreset, seed: int, workers: int) -> list[Stage]:
    """The demo's stages for ``preset`` under ``out``."""
    world, data, train, evals = out / "world", out / "rgbd", out / "train", out / "eval"
    w, d = str(world), str(data)
    stages = [
        Stage("synth", ("synth", "--out", w, "--drives", str(preset.drives), "--frames-per-drive",
                        str(preset.frames_per_drive), "--size", preset.size, "--semantics-every",
                        str(preset.semantics_every), "--seed", str(seed), "--workers", str(workers),
                        "--lidar-gt", "every"),
              outputs=(world,), what="a synthetic world in KITTI's layout, lidar ground truth for every frame"),
        Stage("match-raw", ("match-raw", "--semantics", f"{w}/data_semantics", "--raw", f"{w}/raw", "--mapping",
                            f"{w}/devkit/mapping/train_mapping.txt", "--out", d, "--seed", str(seed),
                            "--ratio", preset.ratio, "--dense-depth", f"{w}/dense_depth", "--workers", str(workers),
                            "--depth-annotated", f"{w}/data_depth_annotated",
                            *(("--folds", str(preset.crossfit)) if preset.crossfit else ())),
              outputs=(data,), after=("synth",),
              what="KITTI Semantics x KITTI Raw -> RGB-D dataset, train / val / test split by drive"),
        Stage("depth-sgbm", ("depth", "--data", d, "--source", "sgbm", "--workers", str(workers)),
              outputs=(data / "depth" / "sgbm",), after=("match-raw",), continues=True, what="stereo depth"),
        Stage("depth-ipbasic", ("depth", "--data", d, "--source", "ipbasic", "--workers", str(workers)),
              outputs=(data / "depth" / "ipbasic",), after=("match-raw",), continues=True,
              what="lidar completion"),
        *_scadc_stages(out, preset, seed),
    ]
    for split in (TUNING_SPLIT, SCORED_SPLIT):
        stages.append(Stage(f"evaluate-depth-{split}", (
            "evaluate-depth", "--data", d, "--source", "sgbm", "--source", "ipbasic", "--source", "scadc",
            "--gt", "dense", "--split", split, "--overwrite"), outputs=(), after=("depth-scadc",),
            what=f"depth against full-frame ground truth on the {split} drives, lower/upper scene"))
    folders = depth_folders(preset)
    evaluations: list[tuple[str, Path]] = []
    for s in preset.seeds:
        def name(base: str, s: int = s) -> str:
            return run_name(base, s, preset.seeds)

        rgb_run = train / name("adapnet_rgb")
        stages.append(_train_seg(name("adapnet_rgb"), "adapnet_rgb_synth.yaml", rgb_run, d, preset,
                                 preset.rgb_steps, s, after=("match-raw",), what="AdapNet++ on RGB"))
        if "adapnet_rgb_matched" in preset.controls:
            stages.append(_train_seg(name("adapnet_rgb_matched"), "adapnet_rgb_synth.yaml",
                                     train / name("adapnet_rgb_matched"), d, preset,
                                     preset.rgb_steps + preset.ssma_steps, s, after=("match-raw",),
                                     what="control: AdapNet++ on RGB with the SSMA chain's RGB-path steps"))
        experts = [(src, f"adapnet_{src}", f"ssma_{src}") for src in preset.sources]
        if "ssma_shuffled" in preset.controls:
            experts.append(("shuffled", "adapnet_shuffled", "ssma_shuffled"))
        for source, expert, fused in experts:
            expert_run, fused_run = train / name(expert), train / name(fused)
            stages.append(_train_seg(name(expert), "adapnet_depth_synth.yaml", expert_run, d, preset,
                                     preset.depth_steps, s, after=(_depth_stage(preset, source),),
                                     depth=folders[source], what=f"the depth expert on {folders[source]} depth"))
            stages.append(_train_seg(
                name(fused), "ssma_synth.yaml", fused_run, d, preset, preset.ssma_steps, s,
                after=(f"train-{name('adapnet_rgb')}", f"train-{name(expert)}"), depth=folders[source],
                extra=_experts(rgb_run, expert_run),
                what=f"SSMA, RGB + {folders[source]} depth, experts frozen"))
        if "ssma_rgb2" in preset.controls:
            second = train / name("adapnet_rgb_second")
            stages.append(_train_seg(name("adapnet_rgb_second"), "adapnet_rgb_synth.yaml", second, d, preset,
                                     preset.rgb_steps, s + SECOND_RGB_SEED, after=("match-raw",),
                                     what="control: a second AdapNet++ on RGB (another seed) for ssma_rgb2"))
            stages.append(_train_seg(
                name("ssma_rgb2"), "ssma_synth.yaml", train / name("ssma_rgb2"), d, preset, preset.ssma_steps, s,
                after=(f"train-{name('adapnet_rgb')}", f"train-{name('adapnet_rgb_second')}"),
                extra=("fusion.second_input=rgb", "data.depth_source=", *_experts(rgb_run, second)),
                what="control: SSMA of two RGB experts, no depth"))
        for model, source, _ in scored_models(preset):
            run = name(model)
            stages.append(_evaluate_seg(run, train / run, d, evals / run, depth=source))
            evaluations.append((run, evals / run))
    first = preset.seeds[0]
    for _, prefix, steps in curve_points(preset):
        rgb_run, expert_run = train / f"{prefix}adapnet_rgb", train / f"{prefix}adapnet_scadc"
        stages.append(_train_seg(f"{prefix}adapnet_rgb", "adapnet_rgb_synth.yaml", rgb_run, d, preset,
                                 steps["adapnet_rgb"], first, after=("match-raw",),
                                 what="learning curve: AdapNet++ on RGB"))
        stages.append(_train_seg(f"{prefix}adapnet_scadc", "adapnet_depth_synth.yaml", expert_run, d, preset,
                                 steps["adapnet_scadc"], first, after=(_depth_stage(preset, "scadc"),),
                                 depth=folders["scadc"], what="learning curve: the depth expert on SCADC depth"))
        stages.append(_train_seg(
            f"{prefix}ssma_scadc", "ssma_synth.yaml", train / f"{prefix}ssma_scadc", d, preset, steps["ssma_scadc"],
            first, after=(f"train-{prefix}adapnet_rgb", f"train-{prefix}adapnet_scadc"), depth=folders["scadc"],
            extra=_experts(rgb_run, expert_run),
            what="learning curve: SSMA, RGB + SCADC depth"))
        for model, source in (("adapnet_rgb", None), ("ssma_scadc", folders["scadc"])):
            run = f"{prefix}{model}"
            stages.append(_evaluate_seg(run, train / run, d, evals / run, depth=source))
    compare = ["compare", "--out", str(out / "report"), "--baseline", "adapnet_rgb", "--examples",
               str(preset.examples), "--bootstrap", str(preset.bootstrap), "--bootstrap-seed", str(seed),
               "--overwrite"]
    for run, folder in evaluations:
        compare += ["--eval", f"{run}={folder}"]
    for a, b in comparison_pairs(preset):
        compare += ["--pair", f"{a}:{b}"]
    stages.append(Stage("compare", tuple(compare), outputs=(out / "report",),
                        after=tuple(f"evaluate-{n}" for n, _ in evaluations),
                        what="the comparison: fixed-class mIoU, paired differences with bootstrap intervals, "
                             "per-class IoU, confusion matrices, examples"))
    return stages


def _experts(rgb_run: Path, second_run: Path) -> tuple[str, str]:
    """The overrides that start an SSMA from two stage-1 runs' best checkpoints (RGB, then the second branch)."""
    return (f"fusion.rgb_checkpoint={rgb_run / 'checkpoints' / 'best.pt'}",
            f"fusion.depth_checkpoint={second_run / 'checkpoints' / 'best.pt'}")


def _train_seg(name: str, config: str, run: Path, data: str, preset: DemoPreset, steps: int, seed: int,
               after: tuple[str, ...], what: str, depth: str | None = None, extra: tuple[str, ...] = ()) -> Stage:
    h, w = parse_size(preset.crop).hw
    argv = ["train-seg", "--config", str(shipped_config(config)), f"data.root={data}", f"train.output_dir={run}",
            f"train.steps={steps}", f"train.seed={seed}", f"train.batch_size={preset.batch}",
            f"augment.resize={preset.seg_resize}", f"augment.crop=[{h},{w}]",
            "augment.val_size=[0,0]", f"train.val_every={steps}", f"train.checkpoint_every={steps}",
            f"data.val_split={TUNING_SPLIT}"]
    if depth:
        argv.append(f"data.depth_source={depth}")
    return Stage(f"train-{name}", (*argv, *extra), outputs=(run,), after=after, training=True, continues=True,
                 what=what)


def _evaluate_seg(name: str, run: Path, data: str, out: Path, depth: str | None) -> Stage:
    argv = ["evaluate-seg", "--checkpoint", str(run / "checkpoints" / "best.pt"), "--data", data, "--split",
            SCORED_SPLIT, "--out", str(out), "--save-predictions", "--overwrite"]
    if depth:
        argv += ["--depth", depth]
    return Stage(f"evaluate-{name}", tuple(argv), outputs=(out,), after=(f"train-{name}",),
                 what=f"mIoU of {name} on the test drives")
