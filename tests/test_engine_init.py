"""Initialisation from other checkpoints (SSMA stage 2 from two stage-1 experts), separate from resuming."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from depthseg.engine import checkpoint as ckpt
from depthseg.engine.checkpoint import InitSource, apply_init_source
from depthseg.engine.logs import read_run_json
from depthseg.engine.toy import ToyTask
from depthseg.engine.trainer import fit
from depthseg.errors import DepthsegError

from .engine_helpers import toy_config


class Expert(nn.Module):
    """A stage-1 model: ``encoder`` and ``decoder``, like AdapNet++."""

    def __init__(self) -> None:
        super().__init__()
        self.encoder = nn.Sequential(nn.Linear(4, 6), nn.BatchNorm1d(6))
        self.decoder = nn.Linear(6, 1)


class Fusion(nn.Module):
    """A stage-2 model: two expert encoders, a fusion and a decoder, like SSMA."""

    def __init__(self) -> None:
        super().__init__()
        self.rgb_encoder = nn.Sequential(nn.Linear(4, 6), nn.BatchNorm1d(6))
        self.depth_encoder = nn.Sequential(nn.Linear(4, 6), nn.BatchNorm1d(6))
        self.fusion = nn.Linear(12, 6)
        self.decoder = nn.Linear(6, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.fusion(torch.cat([self.rgb_encoder(x), self.depth_encoder(x)], 1)))


def expert_checkpoint(folder: Path, seed: int) -> tuple[Path, dict[str, torch.Tensor]]:
    torch.manual_seed(seed)
    model = Expert()
    model.encoder[1].running_mean.fill_(float(seed))  # buffers are copied too
    state = {k: v.clone() for k, v in model.state_dict().items()}
    path = ckpt.save_checkpoint(folder, {"step": 7, "model": state, "config": {}})
    return path, state


class Stage2(ToyTask):
    """The toy data on the fusion model, initialised from two experts; records the weights the first step sees."""

    def __init__(self, cfg, sources) -> None:
        super().__init__(cfg)
        self.sources = sources
        self.first: dict[str, torch.Tensor] | None = None

    def build_model(self) -> nn.Module:
        return Fusion()

    def init_sources(self) -> list[InitSource]:
        return self.sources

    def training_step(self, model, batch):
        if self.first is None:
            self.first = {k: v.detach().clone() for k, v in model.state_dict().items()}
        loss = F.mse_loss(model(batch["x"]), batch["y"])
        return {"total": loss}


def sources(rgb: Path, depth: Path) -> list[InitSource]:
    return [InitSource(str(rgb), {"encoder.": "rgb_encoder."}), InitSource(str(depth), {"encoder.": "depth_encoder."})]


def test_two_experts_initialise_stage_two_and_only_on_a_fresh_start(tmp_path: Path) -> None:
    rgb, rgb_state = expert_checkpoint(tmp_path / "rgb", 1)
    depth, depth_state = expert_checkpoint(tmp_path / "depth", 2)
    cfg = toy_config(tmp_path / "stage2", steps=6, val_every=0)
    task = Stage2(cfg.toy, sources(rgb, depth))
    messages: list[str] = []
    first = fit(task, cfg, stop_after=3, log=messages.append)
    for key, value in rgb_state.items():
        if key.startswith("encoder."):
            assert torch.equal(task.first["rgb_" + key], value), key
            assert torch.equal(task.first["depth_" + key], depth_state[key]), key
    assert any(f"init: 7 tensors from {rgb} (encoder.* -> rgb_encoder.*)" in m for m in messages), messages
    record = read_run_json(tmp_path / "stage2")["init_sources"]
    assert [(r["path"], r["sha256"], r["tensors"]) for r in record] == [
        (str(p), hashlib.sha256(p.read_bytes()).hexdigest(), 7) for p in (rgb, depth)]
    # a resume takes the run's own weights: the sources are not read again (here: they are gone)
    resumed_from = ckpt.load_checkpoint(first.checkpoint)["model"]
    rgb.unlink()
    depth.unlink()
    task = Stage2(cfg.toy, sources(rgb, depth))
    second = fit(task, cfg, resume="auto", log=lambda m: None)
    assert second.status == "completed" and first.status == "paused"
    assert all(torch.equal(task.first[k], v) for k, v in resumed_from.items())
    assert read_run_json(tmp_path / "stage2")["init_sources"] == record  # still the run's provenance


def test_strict_errors_name_the_file_and_the_key(tmp_path: Path) -> None:
    rgb, _ = expert_checkpoint(tmp_path / "rgb", 1)
    cases = [
        ({"encoder.": "rgb_enc."}, "key encoder.0.weight -> rgb_enc.0.weight: the model has no such key"),
        ({"decoder.": "fusion."},
         "key decoder.weight -> fusion.weight: shape [1, 6] in the file, [6, 12] in the model"),
        ({"encoder.": "rgb_encoder.", "head.": "decoder."}, "no key starts with 'head.'"),
    ]
    for key_map, message in cases:
        with pytest.raises(DepthsegError) as e:
            apply_init_source(Fusion(), InitSource(str(rgb), key_map))
        text = str(e.value)
        assert text.startswith(f"{rgb}: ") and message in text and "\n" not in text, text
    with pytest.raises(DepthsegError, match="InitSource with an empty key_map copies nothing"):
        apply_init_source(Fusion(), InitSource(str(rgb), {}))
    with pytest.raises(DepthsegError, match="no such checkpoint"):
        apply_init_source(Fusion(), InitSource(str(tmp_path / "missing.pt"), {"": ""}))
    # strict=False skips what does not fit and counts it
    model = Fusion()
    record = apply_init_source(model, InitSource(str(rgb), {"encoder.": "rgb_encoder.", "decoder.": "fusion."},
                                                 strict=False))
    assert (record["tensors"], record["skipped"]) == (7, 2)


def test_two_sources_may_not_set_one_key(tmp_path: Path) -> None:
    rgb, _ = expert_checkpoint(tmp_path / "rgb", 1)
    depth, _ = expert_checkpoint(tmp_path / "depth", 2)
    cfg = toy_config(tmp_path / "run", steps=2, val_every=0)
    both_rgb = [InitSource(str(rgb), {"encoder.": "rgb_encoder."}),
                InitSource(str(depth), {"encoder.": "rgb_encoder."})]
    with pytest.raises(DepthsegError, match=f"init: {depth}: key encoder.0.weight -> rgb_encoder.0.weight: already "
                                            f"set from {rgb}"):
        fit(Stage2(cfg.toy, both_rgb), cfg, log=lambda m: None)
    with pytest.raises(DepthsegError, match="init_sources\\(\\) must give depthseg.engine.checkpoint.InitSource"):
        fit(Stage2(cfg.toy, [str(rgb)]), cfg, log=lambda m: None)


def test_a_plain_state_dict_is_a_source(tmp_path: Path) -> None:
    torch.manual_seed(0)
    expert = Expert()
    torch.save(expert.state_dict(), tmp_path / "plain.pt")
    model = Fusion()
    apply_init_source(model, InitSource(str(tmp_path / "plain.pt"), {"encoder.": "depth_encoder."}))
    assert torch.equal(model.depth_encoder[0].weight, expert.encoder[0].weight)
