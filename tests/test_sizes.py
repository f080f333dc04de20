"""One size convention, WIDTHxHEIGHT, for every --size (synth, demo, export) and every size of a demo preset; the
demo's sizes themselves unchanged (the [H, W] overrides its stages pass)."""

from __future__ import annotations

import pytest

from depthseg.cli import main
from depthseg.errors import DepthsegError
from depthseg.geometry.image_size import ImageSize, parse_size


def test_parse_size_is_width_by_height():
    assert parse_size("1242x375") == ImageSize(width=1242, height=375) and parse_size("1242x375").hw == (375, 1242)
    assert str(parse_size(" 414X125 ")) == "414x125"
    for bad, rule in (("1242", "WIDTHxHEIGHT"), ("12x8", "at least 16"), ("418x125", "multiples of 4")):
        with pytest.raises(DepthsegError, match=rule):
            parse_size(bad, minimum=16, multiple=4 if bad == "418x125" else 1)


@pytest.mark.parametrize("command", [["synth"], ["demo"], ["export", "ssma"]])
def test_every_size_option_says_width_by_height(command, capsys):
    with pytest.raises(SystemExit):
        main([*command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--size WxH" in text and "WIDTHxHEIGHT, as KITTI's 1242x375" in text and "HxW" not in text


def test_export_reads_its_size_as_width_by_height(tmp_path, monkeypatch):
    import depthseg.export

    seen = {}

    def fake_export(model, checkpoint, out, size, check, overwrite):  # records what the CLI asks for
        seen["size"] = size
        raise DepthsegError("stop here")

    monkeypatch.setattr(depthseg.export, "export_onnx", fake_export)
    assert main(["export", "ssma", "--checkpoint", "c.pt", "--out", str(tmp_path / "m.onnx"), "--size", "768x384"]) == 2
    assert seen["size"] == (384, 768)  # export_onnx's (height, width)
    assert main(["export", "ssma", "--checkpoint", "c.pt", "--out", str(tmp_path / "m.onnx")]) == 2
    assert seen["size"] == (384, 768)  # the default, 768x384 as the help shows


def test_demo_presets_write_sizes_width_by_height_and_keep_their_values():
    from pathlib import Path

    from depthseg.pipeline.demo import PRESETS, demo_stages

    for name, (world, scadc, crop) in {"quick": ("208x64", "208x64", "104x32"),
                                       "default": ("414x125", "416x128", "208x64")}.items():
        preset = PRESETS[name]
        assert (preset.size, preset.scadc_size, preset.crop) == (world, scadc, crop)
        stages = {s.name: s.argv for s in demo_stages(Path("/x"), preset, 0, 1)}
        assert stages["synth"][stages["synth"].index("--size") + 1] == world
        h, w = parse_size(scadc).hw
        assert f"data.resize=[{h},{w}]" in stages["train-scadc"] and f"data.crop=[{h},{w}]" in stages["train-scadc"]
        h, w = parse_size(crop).hw
        assert f"augment.crop=[{h},{w}]" in stages["train-adapnet_rgb"]
    # the values before the convention was one: scadc_size=(128, 416), crop=(64, 208) as (h, w); the quick ones
    assert "data.resize=[128,416]" in {a for s in demo_stages(Path("/x"), PRESETS["default"], 0, 1) for a in s.argv}
    assert "augment.crop=[32,104]" in {a for s in demo_stages(Path("/x"), PRESETS["quick"], 0, 1) for a in s.argv}


def test_demo_refuses_a_bad_size_before_it_writes_anything(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out), "--size", "64"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--size '64': expected WIDTHxHEIGHT" in err
    assert not out.exists()
