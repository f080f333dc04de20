"""Run the paper's experiment on real KITTI folders: the demo's stages with the paths of a config.

  depthseg run --config configs/kitti.yaml [paths.out=runs/kitti ...] [--plan] [--nproc-per-node N]

Stages (each recorded in OUT/stages/<stage>.json; a rerun skips finished ones, resumes an interrupted training and
reruns what depends on a changed input): match-raw, import-dc (the segmentation validation drives held out of
SCADC's training), depth (stereo, lidar completion), train-depth (SCADC), depth scadc, evaluate-depth, optional
Cityscapes pretraining, train-seg (AdapNet++ RGB, the depth expert, SSMA), evaluate-seg, compare.

Training stages run in their own process, under torchrun with --nproc-per-node processes (launch.nproc_per_node)
when that is above 1. --plan prints every stage's command (and what a run would do with it) without running
anything, for a cluster scheduler.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

HELP = "run the whole experiment on real KITTI folders (paths in a config); --plan prints the commands"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, required=True, help="complete YAML config, e.g. configs/kitti.yaml")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="dotted overrides, e.g. paths.out=runs/k2")
    p.add_argument("--plan", action="store_true", help="print the stages' commands and what a run would do")
    p.add_argument("--nproc-per-node", type=int, default=None,
                   help="processes of each training under torchrun (default: launch.nproc_per_node)")


def run(args: argparse.Namespace) -> int:
    from depthseg.cli import resolved_config
    from depthseg.cli.runners import stage_runner, torchrun_command
    from depthseg.engine.config import load_config
    from depthseg.errors import DepthsegError
    from depthseg.pipeline.kitti import KittiRunConfig, kitti_stages
    from depthseg.pipeline.stages import Pipeline

    cfg = load_config(KittiRunConfig, args.config, args.overrides)
    nproc = args.nproc_per_node or cfg.launch.nproc_per_node
    if nproc < 1:
        raise DepthsegError(f"--nproc-per-node must be at least 1, got {nproc}")
    pipeline = Pipeline(kitti_stages(cfg), Path(cfg.paths.out) / "stages", "run", resolved_config)
    if args.plan:
        for stage, action in pipeline.plan():
            argv = stage.command()
            line = shlex.join(["torchrun", *torchrun_command(argv, nproc)[3:]] if stage.training and nproc > 1
                              else ["depthseg", *argv])
            print(f"# {stage.name}: {action}\n{line}")
        return 0
    pipeline.run(stage_runner(nproc))
    print(f"\nrun finished: {Path(cfg.paths.out) / 'report' / 'report.md'}")
    return 0
