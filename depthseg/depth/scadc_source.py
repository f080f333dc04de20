"""``scadc``: SCADC depth completion as a depth source, fusing two other sources' maps with the sparse lidar.

Specs::

    scadc?checkpoint=runs/scadc/checkpoints/last.pt     a depthseg train-depth checkpoint
    scadc?official=latest_net_SCADCNet.pth             the released official state_dict

Options: ``stereo=NAME`` and ``lidar=NAME`` (the input folders under ``depth/``; a checkpoint's defaults are its
config's ``data.stereo`` / ``data.lidar``, the official weights' are ``sgbm`` / ``ipbasic``), ``name=FOLDER`` (the
output folder; default ``scadc``, or ``scadc-official``). The source ``requires`` both input folders, so
``depthseg depth`` checks that their maps exist before it starts.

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

import hashlib
from pathlib import Path
from typing import Any

import cv2
import numpy as np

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


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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


class ScadcSource(DepthSource):
    """SCADC over ``frame.inputs[stereo]``, ``frame.inputs[lidar]`` and the frame's sparse lidar."""

    kind = "scadc"

    def __init__(self, weights: str, kind: str, stereo: str | None = None, lidar: str | None = None,
                 name: str | None = None) -> None:
        self.weights, self.weights_kind = str(weights), kind
        _, config = _load(kind, Path(weights))  # fail at construction, not at the first frame
        data = (config or {}).get("data", {})
        self.stereo = check_folder_name(stereo or data.get("stereo", "sgbm"), "scadc option stereo")
        self.lidar = check_folder_name(lidar or data.get("lidar", "ipbasic"), "scadc option lidar")
        self.resize = tuple(int(v) for v in data.get("resize", (0, 0)))
        self.max_input_depth = float(data.get("max_input_depth", 0.0))
        self.residual = bool((config or {}).get("model", {}).get("residual_heads", False))
        self.fill_holes = bool((config or {}).get("model", {}).get("fill_holes", False))
        self._name = check_folder_name(name or ("scadc-official" if kind == "official" else "scadc"),
                                       "scadc option name")
        self.requires = (self.stereo, self.lidar)
        self._sha = _sha256(Path(weights))
        self._net = None
        self._last: tuple[str, np.ndarray] | None = None

    @classmethod
    def from_spec(cls, spec: SourceSpec) -> ScadcSource:
        if spec.arg is not None:
            raise DepthsegError(f"source {spec.text!r}: scadc takes no ':ARG' (use ?checkpoint=PATH or ?official=PATH)")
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

    @property
    def name(self) -> str:
        return self._name

    @property
    def needs_lidar(self) -> bool:
        return True

    def config(self) -> dict[str, Any]:
        return {"kind": self.kind, self.weights_kind: self.weights, "sha256": self._sha, "stereo": self.stereo,
                "lidar": self.lidar}

    def _network(self):
        if self._net is None:
            self._net, _ = _load(self.weights_kind, Path(self.weights))
        return self._net

    def compute(self, frame: Frame) -> np.ndarray:
        import torch

        stereo, lidar = (np.asarray(frame.inputs[n], np.float32) for n in (self.stereo, self.lidar))
        sparse = np.asarray(frame.sparse_depth, np.float32)
        if self.max_input_depth > 0:
            stereo = np.where(stereo > self.max_input_depth, np.float32(0), stereo)
            lidar = np.where(lidar > self.max_input_depth, np.float32(0), lidar)
        if self.fill_holes:  # as the network does, so that the full-size fusion below agrees
            from scadc import fill_holes

            stereo, lidar = (t.numpy() for t in fill_holes(torch.from_numpy(stereo), torch.from_numpy(lidar)))
        H, W = frame.shape
        rh, rw = self.resize if all(self.resize) else (H, W)
        small = [cv2.resize(m, (rw, rh), interpolation=cv2.INTER_NEAREST) if (rh, rw) != (H, W) else m
                 for m in (stereo, lidar, sparse)]
        x = [torch.from_numpy(np.ascontiguousarray(m))[None, None] for m in small]
        with torch.inference_mode():
            out = self._network()(*x)
        depth, conf, fused = (t[0, 0].numpy() for t in (out.depth, out.confidence, out.fused))
        if (rh, rw) != (H, W):
            up = lambda a: cv2.resize(a, (W, H), interpolation=cv2.INTER_LINEAR)  # noqa: E731
            conf = np.clip(up(conf), 0.0, 1.0)
            if self.residual:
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
