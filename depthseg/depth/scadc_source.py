"""``scadc``: SCADC depth completion as a depth source, fusing two other sources' maps with the sparse lidar.

Specs::

    scadc:checkpoint=runs/scadc/checkpoints/last.pt     a depthseg train-depth checkpoint
    scadc:official=latest_net_SCADCNet.pth             the released official state_dict

Options: ``stereo=NAME`` and ``lidar=NAME`` (the input folders under ``depth/``; a checkpoint's defaults are its
config's ``data.stereo`` / ``data.lidar``, the official weights' those of :mod:`depthseg.completion.inputs`,
``sgbm`` / ``ipbasic``), ``name=FOLDER`` (the
output folder; default ``scadc``, or ``scadc-official``). The source ``requires`` both input folders, so
``depthseg depth`` checks that their maps exist before it starts. The weights are read when the maps are written
(:meth:`ScadcSource.bind`, or the first look at :attr:`ScadcSource.requires`), not when the source is built: its
folder name needs no checkpoint.

A checkpoint trained on resized frames (``data.resize``) runs at that size: the inputs are resized with nearest
neighbours, and the outputs brought back to the frame's size bilinearly. For residual heads the fusion is then
recomputed at full resolution, ``(1 - c) * D_stereo + c * D_lidar + correction`` with the upsampled confidence
``c`` and the upsampled correction ``S_last - D_f``, so that the inputs' full-resolution detail is kept, and
bounded by the minimum and maximum of the network's output over the 3x3 pixels around each (so that an edge's
correction cannot land on the other side of the edge). Input
depths above the checkpoint's ``data.max_input_depth`` (when set) become 0, as in training; with the model's
``fill_holes`` each input's holes take the other input's value, as the network does. The network is the
fast inference form (:meth:`scadc.SCADC.optimize_for_inference`) on the CPU.

Besides ``depth/<name>/<id>.png`` the source writes the lidar confidence M_lidar of each frame to
``depth/<name>-confidence/<id>.png``: a 16-bit PNG, ``M_lidar = value / 65535`` (0 = trust the stereo map,
1 = trust the lidar map).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from depthseg.completion.inputs import DEFAULT_LIDAR, DEFAULT_STEREO
from depthseg.data.layout import DatasetLayout
from depthseg.depth.frame import Frame
from depthseg.depth.source import DepthSource, Options, SourceSpec, check_folder_name
from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_png

CONFIDENCE_SCALE = 65535.0


def confidence_folder(name: str) -> str:
    """The folder of a SCADC source's confidence maps: ``<name>-confidence``."""
    return f"{name}-confidence"


def encode_confidence(confidence: np.ndarray) -> np.ndarray:
    """``[H, W]`` M_lidar in [0, 1] -> uint16 PNG values (``round(c * 65535)``)."""
    return np.round(np.clip(confidence, 0.0, 1.0) * CONFIDENCE_SCALE).astype(np.uint16)


def decode_confidence(values: np.ndarray) -> np.ndarray:
    """uint16 PNG values -> ``[H, W] float32`` M_lidar."""
    return (values.astype(np.float32) / np.float32(CONFIDENCE_SCALE)).astype(np.float32)


def _load(kind: str, path: Path):
    """(model in the fast form, checkpoint config dict or None)."""

    from depthseg.completion.task import load_trained
    from scadc import load_official_checkpoint

    if not path.is_file():
        raise DepthsegError(f"{path}: {kind} file not found")
    if kind == "official":
        try:
            model = load_official_checkpoint(path)
        except (ValueError, RuntimeError, OSError) as e:
            raise DepthsegError(f"{path}: not an official SCADC state_dict ({e})") from None
        return model.optimize_for_inference(), None
    model, state = load_trained(path)
    return model.eval().optimize_for_inference(), state["config"]


@dataclass(frozen=True)
class ScadcSettings:
    """What a SCADC source reads from its weights: its inputs and how the network runs (see the module doc)."""

    stereo: str
    lidar: str
    resize: tuple[int, int]
    max_input_depth: float
    residual: bool
    fill_holes: bool
    sha256: str


class ScadcSource(DepthSource):
    """SCADC over ``frame.inputs[stereo]``, ``frame.inputs[lidar]`` and the frame's sparse lidar."""

    kind = "scadc"

    def __init__(self, weights: str, kind: str, stereo: str | None = None, lidar: str | None = None,
                 name: str | None = None) -> None:
        self.weights, self.weights_kind = str(weights), kind
        self._stereo = check_folder_name(stereo, "scadc option stereo") if stereo else None
        self._lidar = check_folder_name(lidar, "scadc option lidar") if lidar else None
        self._name = check_folder_name(name or ("scadc-official" if kind == "official" else "scadc"),
                                       "scadc option name")
        self._settings: ScadcSettings | None = None
        self._net = None
        self._last: tuple[str, np.ndarray] | None = None

    @classmethod
    def from_spec(cls, spec: SourceSpec) -> ScadcSource:
        opts = Options(spec)
        checkpoint = opts.get("checkpoint", "", str)
        official = opts.get("official", "", str)
        stereo = opts.get("stereo", "", str) or None
        lidar = opts.get("lidar", "", str) or None
        name = opts.get("name", "", str) or None
        opts.done()
        if bool(checkpoint) == bool(official):
            raise DepthsegError(f"source {spec.text!r}: give exactly one of checkpoint=PATH or official=PATH")
        return cls(checkpoint or official, "checkpoint" if checkpoint else "official", stereo, lidar, name)

    def __getstate__(self) -> dict[str, Any]:  # worker processes load the network themselves
        return {**self.__dict__, "_net": None, "_last": None}

    def settings(self) -> ScadcSettings:
        """The settings of the weights (read, and the network loaded, on the first call).

        Raises:
            DepthsegError: the weights file is missing or not SCADC weights of its kind.
        """
        if self._settings is None:
            from depthseg.engine.checkpoint import file_sha256  # imports torch: only with the weights

            net, config = _load(self.weights_kind, Path(self.weights))
            data = (config or {}).get("data", {})
            model = (config or {}).get("model", {})
            self._settings = ScadcSettings(
                stereo=self._stereo or check_folder_name(data.get("stereo", DEFAULT_STEREO), "checkpoint data.stereo"),
                lidar=self._lidar or check_folder_name(data.get("lidar", DEFAULT_LIDAR), "checkpoint data.lidar"),
                resize=tuple(int(v) for v in data.get("resize", (0, 0))),
                max_input_depth=float(data.get("max_input_depth", 0.0)),
                residual=bool(model.get("residual_heads", False)), fill_holes=bool(model.get("fill_holes", False)),
                sha256=file_sha256(Path(self.weights)))
            self._net = net
        return self._settings

    def bind(self, layout: Any) -> None:
        """Read the weights, so that a bad file stops the run before its first frame."""
        self.settings()

    @property
    def requires(self) -> tuple[str, ...]:  # type: ignore[override]
        s = self.settings()
        return (s.stereo, s.lidar)

    @property
    def name(self) -> str:
        return self._name

    @property
    def needs_lidar(self) -> bool:
        return True

    def config(self) -> dict[str, Any]:
        s = self.settings()
        return {"kind": self.kind, self.weights_kind: self.weights, "sha256": s.sha256, "stereo": s.stereo,
                "lidar": s.lidar}

    def _network(self):
        if self._net is None:
            self._net, _ = _load(self.weights_kind, Path(self.weights))
        return self._net

    def compute(self, frame: Frame) -> np.ndarray:
        import torch

        s = self.settings()
        stereo, lidar = (np.asarray(frame.inputs[n], np.float32) for n in (s.stereo, s.lidar))
        sparse = np.asarray(frame.sparse_depth, np.float32)
        if s.max_input_depth > 0:
            stereo = np.where(stereo > s.max_input_depth, np.float32(0), stereo)
            lidar = np.where(lidar > s.max_input_depth, np.float32(0), lidar)
        if s.fill_holes:  # as the network does, so that the full-size fusion below agrees
            from scadc import fill_holes

            stereo, lidar = (t.numpy() for t in fill_holes(torch.from_numpy(stereo), torch.from_numpy(lidar)))
        H, W = frame.shape
        rh, rw = s.resize if all(s.resize) else (H, W)
        small = [cv2.resize(m, (rw, rh), interpolation=cv2.INTER_NEAREST) if (rh, rw) != (H, W) else m
                 for m in (stereo, lidar, sparse)]
        x = [torch.from_numpy(np.ascontiguousarray(m))[None, None] for m in small]
        with torch.inference_mode():
            out = self._network()(*x)
        depth, conf, fused = (t[0, 0].numpy() for t in (out.depth, out.confidence, out.fused))
        if (rh, rw) != (H, W):
            up = lambda a: cv2.resize(a, (W, H), interpolation=cv2.INTER_LINEAR)  # noqa: E731
            conf = np.clip(up(conf), 0.0, 1.0)
            if s.residual:
                full = (1.0 - conf) * stereo + conf * lidar + up(depth - fused)
                # bounded by the network's own output around each pixel: at an edge the upsampled correction of one
                # side would otherwise land on the other (a -40 m correction on an 18 m wall gives 0 m)
                box = np.ones((3, 3), np.uint8)
                lo = cv2.resize(cv2.erode(depth, box), (W, H), interpolation=cv2.INTER_NEAREST)
                hi = cv2.resize(cv2.dilate(depth, box), (W, H), interpolation=cv2.INTER_NEAREST)
                depth = np.clip(full, lo, hi)
            else:
                depth = up(depth)
        self._last = (frame.frame_id, conf.astype(np.float32))
        return depth.astype(np.float32)

    def write_extras(self, layout: DatasetLayout, frame_id: str) -> None:
        """Write the confidence map of the frame just computed (see the module doc)."""
        if self._last is None or self._last[0] != frame_id:
            raise DepthsegError(f"frame {frame_id}: source {self.name!r} has no confidence map for it")
        path = layout.root / "depth" / confidence_folder(self.name) / f"{frame_id}.png"
        atomic_write_png(path, encode_confidence(self._last[1]))
