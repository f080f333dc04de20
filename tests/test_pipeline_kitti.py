"""depthseg run on real KITTI paths: the plan of stages, torchrun for trainings, the held-out drives."""

from __future__ import annotations

import shlex

from depthseg.cli import main


def test_run_plan_prints_every_stage_with_torchrun_for_trainings(tmp_path, capsys):
    out = tmp_path / "kitti"
    assert main(["run", "--config", "configs/kitti.yaml", "--plan", "--nproc-per-node", "4",
                 f"paths.out={out}", "paths.raw=/data/raw"]) == 0
    printed = capsys.readouterr().out
    lines = printed.splitlines()
    stages = [ln[2:].split(":")[0] for ln in lines if ln.startswith("# ")]
    assert stages[:2] == ["match-raw", "import-dc"] and stages[-1] == "compare"
    assert {"train-scadc", "depth-scadc-semantics", "train-adapnet_rgb", "train-ssma_scadc"} <= set(stages)
    assert all(ln.endswith(": run") for ln in lines if ln.startswith("# "))
    train = [ln for ln in lines if "train-depth" in ln or "train-seg" in ln]
    assert train and all(ln.startswith("torchrun --standalone --nproc_per_node=4 -m depthseg") for ln in train)
    assert f"--holdout-drives {out}/semantics/splits/val_drives.txt" in printed  # SCADC never sees seg val drives
    assert "--raw /data/raw" in printed
    assert not (out / "stages").exists()  # --plan runs nothing


def test_run_refuses_an_unknown_config_key(tmp_path, capsys):
    assert main(["run", "--config", "configs/kitti.yaml", "--plan", "paths.nowhere=1"]) == 2
    assert "paths.nowhere" in capsys.readouterr().err


def test_the_papers_inputs_psmnet_and_ssdc_can_feed_scadc(tmp_path, capsys):
    """stages.stereo / stages.lidar select the released networks: their depth stages run one process each (the
    network batches frames), SCADC trains on their folders; --plan needs no weights (the folders are named from
    the specs); the default stays SGBM + IP-Basic."""
    weights = tmp_path / "not_yet" / "weights"
    psm, ssdc = weights / "pretrained_model_KITTI2015.tar", weights / "model_best.pth.tar"
    out = tmp_path / "kitti"
    assert main(["run", "--config", "configs/kitti.yaml", "--plan", f"paths.out={out}",
                 f"stages.stereo=psmnet:checkpoint={psm},batch=2", f"stages.lidar=ssdc:checkpoint={ssdc}"]) == 0
    lines = capsys.readouterr().out.splitlines()
    depth = [shlex.split(ln) for ln in lines if ln.startswith("depthseg depth ")]
    psm_runs = [a for a in depth if a[a.index("--source") + 1] == f"psmnet:checkpoint={psm},batch=2"]
    ssdc_runs = [a for a in depth if a[a.index("--source") + 1] == f"ssdc:checkpoint={ssdc}"]
    assert len(psm_runs) == len(ssdc_runs) == 2  # Depth Completion and Semantics
    assert all(a[-2:] == ["--workers", "1"] for a in psm_runs + ssdc_runs)
    assert f"depth --data {out}/dc --source psmnet:checkpoint={psm},batch=2 --workers 1" in "\n".join(lines)
    train = next(ln for ln in lines if "train-depth" in ln)
    assert "data.stereo=psmnet" in train and "data.lidar=ssdc" in train
    assert any(ln.endswith("--source psmnet --source ssdc --source scadc --gt groundtruth --split val --overwrite")
               for ln in lines)  # evaluate-depth scores the two input folders
    assert not weights.parent.exists()
    assert main(["run", "--config", "configs/kitti.yaml", "--plan", f"paths.out={out}"]) == 0
    default = capsys.readouterr().out
    assert "--source sgbm --workers 8" in default and "--source ipbasic --workers 8" in default
    assert "data.stereo=sgbm" in default and "--source psmnet" not in default and "data.lidar=ipbasic" in default


def test_plan_names_the_folder_of_an_external_source_that_does_not_exist_yet(tmp_path, capsys):
    """The stereo maps of a network run elsewhere (PSMNet) are named from the spec: --plan needs no folder."""
    out, psm = tmp_path / "kitti", tmp_path / "not_yet" / "disp_psmnet"
    assert main(["run", "--config", "configs/kitti.yaml", "--plan", f"paths.out={out}",
                 f"stages.stereo=external:{psm},kind=disparity"]) == 0
    printed = capsys.readouterr().out
    assert f"depth --data {out}/dc --source external:{psm},kind=disparity" in printed
    assert "data.stereo=external-disp_psmnet" in printed and "--source external-disp_psmnet" in printed
    assert not psm.parent.exists()
