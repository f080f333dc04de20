"""The paper's experiment on real KITTI folders (``depthseg run --config configs/kitti.yaml``).

The same stages as the demo, on real paths:

1. ``match-raw``: KITTI Semantics x KITTI Raw -> ``OUT/semantics`` (split by drive, Depth Completion's validation
   drives first), with Depth Completion ground truth where a frame has it;
2. ``import-dc``: KITTI Depth Completion -> ``OUT/dc``, the segmentation validation drives held out of SCADC's
   training (``--holdout-drives``);
3. ``depth``: the stereo and lidar-completion maps SCADC fuses, on both datasets;
4. ``train-depth``: SCADC on ``OUT/dc``;  5. ``depth``: SCADC on ``OUT/semantics``;  6. ``evaluate-depth``;
7. optional Cityscapes pretraining (``import-cityscapes``; the two experts on Cityscapes RGB-D);
8. ``train-seg``: AdapNet++ RGB, the depth expert on SCADC depth, SSMA; ``evaluate-seg``; ``compare``.

Training stages run under torchrun with ``launch.nproc_per_node`` processes; ``--plan`` prints every command for a
cluster scheduler instead (the depth maps of Depth Completion's 86k frames split with ``depth --shard K/N``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from depthseg.completion.inputs import DEFAULT_LIDAR, DEFAULT_STEREO
from depthseg.configs import shipped_config
from depthseg.depth.network_source import NetworkSource
from depthseg.depth.registry import SOURCES, parse_spec, source_argv, source_folder
from depthseg.pipeline.stages import Stage


@dataclasses.dataclass(frozen=True)
class KittiPaths:
    """The ``paths:`` section: KITTI folders (and optional Cityscapes) and the output folder.

    Attributes:
        semantics: KITTI Semantics ``data_semantics``. raw: KITTI Raw root (``<date>/<date>_drive_NNNN_sync``).
        mapping: the stereo/flow devkit's ``mapping/train_mapping.txt``.
        depth_velodyne, depth_annotated: KITTI Depth Completion's two archives.
        cityscapes: Cityscapes root for RGB-D pretraining (empty = none).
        out: where every stage writes.
    """

    semantics: str = "data_semantics"
    raw: str = "kitti_raw"
    mapping: str = "devkit/mapping/train_mapping.txt"
    depth_velodyne: str = "data_depth_velodyne"
    depth_annotated: str = "data_depth_annotated"
    cityscapes: str = ""
    out: str = "runs/kitti"


@dataclasses.dataclass(frozen=True)
class KittiStages:
    """The ``stages:`` section: depth sources and training configs (paths relative to the shipped configs/).

    Attributes:
        stereo, lidar: depth source specs SCADC fuses (the grammar of :mod:`depthseg.depth.registry`): ``sgbm`` and
            ``ipbasic`` (the default, no weights needed), or the paper's inputs with their released weights,
            ``psmnet:checkpoint=PATH`` and ``ssdc:checkpoint=PATH`` (run with one ``depth`` process each), or
            ``external:DIR,kind=disparity``...; their folders are named from the spec alone, so ``--plan`` needs
            none of their inputs (no weights, no folder).
        scadc, adapnet_rgb, adapnet_depth, ssma: configs of the trainings.
        adapnet_rgb_cityscapes, adapnet_depth_cityscapes: pretraining configs (with ``paths.cityscapes``).
        seeds: training seeds of the segmenters.
    """

    stereo: str = DEFAULT_STEREO
    lidar: str = DEFAULT_LIDAR
    scadc: str = "scadc_kitti.yaml"
    adapnet_rgb: str = "adapnet_rgb_kitti.yaml"
    adapnet_depth: str = "adapnet_depth_kitti.yaml"
    ssma: str = "ssma_kitti.yaml"
    adapnet_rgb_cityscapes: str = "adapnet_rgb_cityscapes.yaml"
    adapnet_depth_cityscapes: str = "adapnet_depth_cityscapes.yaml"
    seeds: tuple[int, ...] = (0,)


@dataclasses.dataclass(frozen=True)
class KittiLaunch:
    """The ``launch:`` section. nproc_per_node: processes of each training (torchrun); workers: processes of the
    data tools."""

    nproc_per_node: int = 1
    workers: int = 8


@dataclasses.dataclass(frozen=True)
class KittiRunConfig:
    paths: KittiPaths = KittiPaths()
    stages: KittiStages = KittiStages()
    launch: KittiLaunch = KittiLaunch()


def _config(name: str) -> str:
    path = Path(name)
    return str(path if path.is_absolute() or path.exists() else shipped_config(name))


def _depth_workers(spec: str, workers: str) -> str:
    """``--workers`` of a depth stage: one process for a network source (``psmnet``, ``ssdc``: it batches frames
    on the GPU; more processes would each load the network), ``launch.workers`` for the others."""
    return "1" if issubclass(SOURCES[parse_spec(spec).name], NetworkSource) else workers


def kitti_stages(cfg: KittiRunConfig) -> list[Stage]:
    p, st, workers = cfg.paths, cfg.stages, str(cfg.launch.workers)
    out = Path(p.out)
    sem, dc, train, evals = out / "semantics", out / "dc", out / "train", out / "eval"
    stereo, lidar = source_folder(st.stereo), source_folder(st.lidar)
    stages = [
        Stage("match-raw", ("match-raw", "--semantics", p.semantics, "--raw", p.raw, "--mapping", p.mapping,
                            "--out", str(sem), "--depth-annotated", p.depth_annotated, "--split-by", "dc",
                            "--workers", workers), outputs=(sem,), what="KITTI Semantics x KITTI Raw"),
        Stage("import-dc", ("import-dc", "--velodyne", p.depth_velodyne, "--annotated", p.depth_annotated, "--raw",
                            p.raw, "--out", str(dc), "--holdout-drives", str(sem / "splits" / "val_drives.txt"),
                            "--workers", workers), outputs=(dc,), after=("match-raw",),
              what="KITTI Depth Completion, the segmentation validation drives held out"),
    ]
    for data, tag, after in ((dc, "dc", "import-dc"), (sem, "semantics", "match-raw")):
        for spec, folder in ((st.stereo, stereo), (st.lidar, lidar)):
            stages.append(Stage(f"depth-{folder}-{tag}", ("depth", "--data", str(data), "--source", spec,
                                                          "--workers", _depth_workers(spec, workers)),
                                outputs=(data / "depth" / folder,), after=(after,), continues=True))
    scadc_run = train / "scadc"
    stages += [
        Stage("train-scadc", ("train-depth", "--config", _config(st.scadc), f"data.root={dc}",
                              f"data.stereo={stereo}", f"data.lidar={lidar}", f"train.output_dir={scadc_run}"),
              outputs=(scadc_run,), after=(f"depth-{stereo}-dc", f"depth-{lidar}-dc"), training=True,
              continues=True, what="SCADC on Depth Completion's training drives"),
        Stage("depth-scadc-semantics", ("depth", "--data", str(sem),
                                        *source_argv("scadc", checkpoint=str(scadc_run / "checkpoints" / "last.pt")),
                                        "--workers", "1"),
              outputs=(sem / "depth" / "scadc", sem / "depth" / "scadc-confidence"),
              after=("train-scadc", f"depth-{stereo}-semantics", f"depth-{lidar}-semantics"), continues=True),
        Stage("evaluate-depth", ("evaluate-depth", "--data", str(sem), "--source", stereo, "--source", lidar,
                                 "--source", "scadc", "--gt", "groundtruth", "--split", "val", "--overwrite"),
              after=("depth-scadc-semantics",)),
    ]
    init_rgb: tuple[str, ...] = ()
    init_depth: tuple[str, ...] = ()
    if p.cityscapes:
        cs = out / "cityscapes"
        stages.append(Stage("import-cityscapes", ("import-cityscapes", "--root", p.cityscapes, "--out", str(cs)),
                            outputs=(cs,)))
        for name, config in (("rgb", st.adapnet_rgb_cityscapes), ("depth", st.adapnet_depth_cityscapes)):
            run = train / f"adapnet_{name}_cityscapes"
            stages.append(Stage(f"train-adapnet_{name}_cityscapes", ("train-seg", "--config", _config(config),
                                                                     f"data.root={cs}", f"train.output_dir={run}"),
                                outputs=(run,), after=("import-cityscapes",), training=True, continues=True))
        init_rgb = (f"model.init_checkpoint={train / 'adapnet_rgb_cityscapes' / 'checkpoints' / 'best.pt'}",)
        init_depth = (f"model.init_checkpoint={train / 'adapnet_depth_cityscapes' / 'checkpoints' / 'best.pt'}",)
    evaluations = []
    for seed in st.seeds:
        sfx = "" if len(st.seeds) == 1 else f"@{seed}"
        rgb, expert, fused = f"adapnet_rgb{sfx}", f"adapnet_scadc{sfx}", f"ssma_scadc{sfx}"
        pre_rgb = ("train-adapnet_rgb_cityscapes",) if p.cityscapes else ()
        pre_depth = ("train-adapnet_depth_cityscapes",) if p.cityscapes else ()
        common = (f"data.root={sem}", f"train.seed={seed}")
        stages += [
            Stage(f"train-{rgb}", ("train-seg", "--config", _config(st.adapnet_rgb), *common,
                                   f"train.output_dir={train / rgb}", *init_rgb),
                  outputs=(train / rgb,), after=("match-raw", *pre_rgb), training=True, continues=True),
            Stage(f"train-{expert}", ("train-seg", "--config", _config(st.adapnet_depth), *common,
                                      "data.depth_source=scadc", f"train.output_dir={train / expert}", *init_depth),
                  outputs=(train / expert,), after=("depth-scadc-semantics", *pre_depth), training=True,
                  continues=True),
            Stage(f"train-{fused}", ("train-seg", "--config", _config(st.ssma), *common, "data.depth_source=scadc",
                                     f"train.output_dir={train / fused}",
                                     f"fusion.rgb_checkpoint={train / rgb / 'checkpoints' / 'best.pt'}",
                                     f"fusion.depth_checkpoint={train / expert / 'checkpoints' / 'best.pt'}"),
                  outputs=(train / fused,), after=(f"train-{rgb}", f"train-{expert}"), training=True,
                  continues=True),
        ]
        for name, depth in ((rgb, None), (fused, "scadc")):
            argv = ["evaluate-seg", "--checkpoint", str(train / name / "checkpoints" / "best.pt"), "--data",
                    str(sem), "--split", "val", "--out", str(evals / name), "--save-predictions", "--overwrite"]
            if depth:
                argv += ["--depth", depth]
            stages.append(Stage(f"evaluate-{name}", tuple(argv), outputs=(evals / name,), after=(f"train-{name}",)))
            evaluations.append((name, evals / name))
    compare = ["compare", "--out", str(out / "report"), "--baseline", "adapnet_rgb", "--overwrite"]
    for name, folder in evaluations:
        compare += ["--eval", f"{name}={folder}"]
    stages.append(Stage("compare", tuple(compare), outputs=(out / "report",),
                        after=tuple(f"evaluate-{n}" for n, _ in evaluations)))
    return stages
