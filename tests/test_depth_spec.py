"""The source spec grammar (``NAME:KEY=VALUE,...``, :mod:`depthseg.depth.registry`): parsing, the old ``?``/``&``
form refused with its new spelling, ``--source-arg`` for values a spec cannot hold, and folder names from the spec
alone."""

from __future__ import annotations

import re

import pytest

from depthseg.cli import main
from depthseg.depth.registry import build_source, format_spec, parse_spec, source_argv, source_folder
from depthseg.errors import DepthsegError
from depthseg.io.depth_png import read_depth_png

from .test_depth_cli import _dataset


@pytest.mark.parametrize("text, name, params", [
    ("sgbm", "sgbm", ()),
    ("sgbm:mode=hh,fill=background", "sgbm", (("mode", "hh"), ("fill", "background"))),
    ("scadc:checkpoint=runs/s/last.pt,stereo=psmnet", "scadc", (("checkpoint", "runs/s/last.pt"),
                                                               ("stereo", "psmnet"))),
    ("external:psmnet_out,kind=disparity", "external", (("dir", "psmnet_out"), ("kind", "disparity"))),
    ("external:dir=/maps/a=b", "external", (("dir", "/maps/a=b"),)),  # the first '=' ends the key
    ("external:C:/maps", "external", (("dir", "C:/maps"),)),  # the first ':' ends the name
    ("shuffle:scadc,seed=1", "shuffle", (("folder", "scadc"), ("seed", "1"))),
    ("pick:a, b ,c,name=x", "pick", (("from", "a"), ("from", "b"), ("from", "c"), ("name", "x"))),
    ("pick:from=a,from=b", "pick", (("from", "a"), ("from", "b"))),
])
def test_specs_parse_to_their_source_and_options(text, name, params):
    spec = parse_spec(text)
    assert (spec.name, spec.params, spec.text) == (name, params, text)


@pytest.mark.parametrize("old, new", [
    ("scadc?checkpoint=P&stereo=psmnet", "scadc:checkpoint=P,stereo=psmnet"),
    ("sgbm?mode=hh&fill=background", "sgbm:mode=hh,fill=background"),
    ("ipbasic?method=multiscale", "ipbasic:method=multiscale"),
    ("external:psmnet_out?kind=disparity", "external:psmnet_out,kind=disparity"),
    ("pick:scadc-fold0,scadc-fold1,scadc?name=scadc-xfit", "pick:scadc-fold0,scadc-fold1,scadc,name=scadc-xfit"),
    ("shuffle:sgbm?seed=2", "shuffle:sgbm,seed=2"),
])
def test_the_old_form_is_refused_with_its_new_spelling(old, new):
    with pytest.raises(DepthsegError, match=re.escape(f"form is gone ('?' and '&' are shell characters); write {new}")):
        build_source(old)
    assert parse_spec(new).name == old.split("?")[0].split(":")[0]  # the spelling shown parses


@pytest.mark.parametrize("text, message", [
    ("", "no source name"),
    ("psm", "unknown depth source 'psm'; valid: external, ipbasic, pick, psmnet, scadc, sgbm, shuffle, ssdc"),
    ("sgbm:", "an empty item"),
    ("pick:a,,b", "an empty item"),
    ("sgbm:hh", "'hh' is not KEY=VALUE (sgbm takes options only"),
    ("external:/maps/a=b", "'/maps/a' (in '/maps/a=b') is not an option name"),
    ("pick:a,name=x,b", "the bare value 'b' comes after a KEY=VALUE item"),
    ("sgbm:mode=hh,mode=3way", "option 'mode' given twice"),
    ("external:a,dir=b", "option 'dir' given twice"),
    ("sgbm:Mode=hh", "'Mode' (in 'Mode=hh') is not an option name"),
    ("scadc:stereo=psmnet", "give exactly one of checkpoint=PATH or official=PATH"),
])
def test_bad_specs_are_refused_naming_the_problem(text, message):
    with pytest.raises(DepthsegError, match=re.escape(message)):
        build_source(text)


def test_a_folder_name_needs_no_input(tmp_path):
    """Building a source reads no file: an external folder, a checkpoint or the official weights that do not exist
    yet still give the folder name (``depthseg run --plan`` names every folder before any stage ran)."""
    nowhere = tmp_path / "nowhere"
    assert source_folder(f"external:{nowhere / 'disp_psmnet'},kind=auto") == "external-disp_psmnet"
    assert build_source(f"external:{nowhere / 'disp_psmnet'},kind=auto").map_kind == "disparity"
    assert source_folder(f"scadc:checkpoint={nowhere / 'last.pt'}") == "scadc"
    assert source_folder(f"scadc:official={nowhere / 'w.pth'},name=paper") == "paper"
    assert source_folder(f"psmnet:checkpoint={nowhere / 'pretrained_model_KITTI2015.tar'},maxdisp=96") == \
        "psmnet-maxdisp-96"
    assert source_folder(f"ssdc:checkpoint={nowhere / 'model_best.pth.tar'},device=cuda") == "ssdc"  # asks no GPU
    assert source_folder("shuffle:scadc-xfit,seed=3") == "shuffle-scadc-xfit-seed-3"
    assert source_folder("pick:a,b") == "pick-a-b"
    assert source_folder("external", [f"dir={nowhere / 'x,y'}", "name=xy"]) == "xy"


def test_format_spec_and_source_argv_invert_the_parser(tmp_path):
    assert format_spec("pick", **{"from": ["a", "b"]}, name="x") == "pick:a,b,name=x"
    assert format_spec("external", dir="/m/a=b", kind="depth") == "external:dir=/m/a=b,kind=depth"
    assert format_spec("sgbm") == "sgbm"
    for params in ({"checkpoint": "/r/last.pt", "name": "s"}, {"official": "/w.pth", "stereo": "psmnet"}):
        assert parse_spec(format_spec("scadc", **params)).params == tuple(params.items())
    with pytest.raises(DepthsegError, match="cannot be written in a spec"):
        format_spec("scadc", checkpoint="/runs/a,b/last.pt")
    argv = source_argv("scadc", checkpoint="/runs/a,b/last.pt", name="s")
    assert argv == ["--source", "scadc:name=s", "--source-arg", "checkpoint=/runs/a,b/last.pt"]
    spec = parse_spec(argv[1], [argv[3]])
    assert dict(spec.params) == {"name": "s", "checkpoint": "/runs/a,b/last.pt"}


def test_cli_refuses_the_old_form_in_one_line_and_writes_nothing(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    assert main(["depth", "--data", str(layout.root), "--source", "sgbm?num_disparities=32&fill=background"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "write sgbm:num_disparities=32,fill=background" in err
    assert not (layout.root / "depth").exists()


def test_source_arg_gives_a_path_holding_a_comma_and_an_equals_sign(tmp_path, capsys):
    layout, gt = _dataset(tmp_path)
    odd = tmp_path / "maps,v=2"
    odd.mkdir()
    for fid in ("a", "b"):
        (odd / f"{fid}.png").write_bytes((layout.root / "dense" / f"{fid}.png").read_bytes())
    assert main(["depth", "--data", str(layout.root), "--source", "external:kind=depth", "--source-arg",
                 f"dir={odd}", "--name", "odd"]) == 0
    assert (read_depth_png(layout.depth("odd", "a")) == read_depth_png(layout.root / "dense" / "a.png")).all()
    capsys.readouterr()
    assert main(["depth", "--data", str(layout.root), "--source", "sgbm", "--source-arg", "mode"]) == 2
    assert "--source-arg 'mode': expected KEY=VALUE" in capsys.readouterr().err
    assert main(["depth", "--data", str(layout.root), "--source", "sgbm", "--name", "mine"]) == 2
    assert "unknown option(s) name (valid: num_disparities" in capsys.readouterr().err


def test_a_source_with_a_params_dataclass_is_added_in_a_few_lines():
    """What the registry's docstring promises a new source (PSMNet, SSDC, ...): a frozen dataclass of its options
    and a one-line ``from_spec``; the spec then converts, checks and refuses as for the built-in sources."""
    from dataclasses import dataclass

    from depthseg.depth import registry
    from depthseg.depth.source import DepthSource, Options

    @dataclass(frozen=True)
    class NetParams:
        weights: str  # required
        max_disp: int = 192
        refine: bool = False
        views: tuple[str, ...] = ()
        mode: str = "fast"

    class NetSource(DepthSource):
        kind = "toynet"
        main = "weights"

        def __init__(self, params: NetParams) -> None:
            self.params = params

        @classmethod
        def from_spec(cls, spec):
            return cls(Options(spec).fill(NetParams, choices={"mode": ("fast", "slow")}))

        @property
        def name(self) -> str:
            return "toynet"

        def compute(self, frame):
            raise NotImplementedError

    registry.register(NetSource)
    try:
        p = build_source("toynet:w.pth,max_disp=96,refine=yes,views=a,views=b").params
        assert p == NetParams(weights="w.pth", max_disp=96, refine=True, views=("a", "b"))
        assert build_source("toynet", ["weights=/a,b.pth"]).params.weights == "/a,b.pth"
        for text, message in [("toynet", "give weights=..."),
                              ("toynet:w,max_disp=x", "max_disp='x' is not a valid int"),
                              ("toynet:w,refine=maybe", "refine='maybe' is not a valid boolean"),
                              ("toynet:w,mode=odd", "mode='odd' must be one of fast, slow"),
                              ("toynet:w,depth=1", "unknown option(s) depth (valid: weights, max_disp, refine, views")]:
            with pytest.raises(DepthsegError, match=re.escape(message)):
                build_source(text)
        with pytest.raises(ValueError, match="registered twice"):
            registry.register(NetSource)
    finally:
        registry.SOURCES.pop("toynet")
