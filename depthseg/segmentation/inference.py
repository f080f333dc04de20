"""Run a trained segmenter on frames: the thin glue between a checkpoint and the evaluation or prediction code.

A :class:`FramePredictor` wraps a network (from a checkpoint: :func:`load_predictor`, over the one loader
:func:`depthseg.segmentation.checkpoint.load_segmenter`) and predicts ``[H, W]`` train ids for an RGB image and the
other inputs the network reads (its encoded depth from the one ``depthseg.encodings.depth_input`` function, or,
for a stage-3 model with SCADC inside, the dataset's raw SCADC inputs: the stereo and lidar-completion maps and
the sparse lidar). :meth:`FramePredictor.predict` makes the batch: every input is resized by the training scale
(``augment.resize``; the image bilinearly, the maps with nearest resampling) and padded to a multiple of the
network's stride; :meth:`FramePredictor.forward` runs the network on that batch; the logits are cropped back and
resized (bilinear) to the label's size before the argmax, so scores are always taken at the label's resolution.
An SSMA of two RGB branches (``fusion.second_input: rgb``) is an RGB model here: it reads the image alone (in
both branches) and no depth.

:class:`SavedPredictions` is the other predictor: PNGs of train ids written earlier (``evaluate-seg --predictions``).
"""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.nn import functional as nnf

from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_rgb
from depthseg.segmentation.checkpoint import Segmenter, load_segmenter
from depthseg.segmentation.evaluate import PRED_DIR, read_train_ids

STRIDE = 32  # AdapNet++ / SSMA downsample by 16 and their eASPP keeps the size; 32 leaves room for a deeper body


class SavedPredictions:
    """Predictions read from ``FOLDER/<id>.png`` (or ``FOLDER/pred/<id>.png`` of an evaluation folder)."""

    def __init__(self, folder: str | Path) -> None:
        folder = Path(folder)
        if not folder.is_dir():
            raise DepthsegError(f"{folder}: predictions folder not found")
        self.folder = folder / PRED_DIR if (folder / PRED_DIR).is_dir() else folder

    def __call__(self, layout: DatasetLayout, frame_id: str, shape: tuple[int, int]) -> np.ndarray:
        path = self.folder / f"{frame_id}.png"
        if not path.is_file():
            raise DepthsegError(f"{path}: prediction not found for frame {frame_id}")
        pred = read_train_ids(path)
        if pred.shape != tuple(shape):
            raise DepthsegError(f"{path}: prediction of size {pred.shape[1]}x{pred.shape[0]}, the label is "
                                f"{shape[1]}x{shape[0]}")
        return pred


#: the inputs a network can read (``depthseg.segmentation.dataset``'s sample keys); SCADC's three come together
INPUTS = ("rgb", "depth", "stereo", "lidar", "sparse")
COMPLETION_MAPS = ("stereo", "lidar", "sparse")  # the order SCADC takes them


class FramePredictor:
    """A network in eval mode that maps an image and the other inputs it reads to train ids.

    Args:
        model: called with the batch's tensors named by ``inputs``, in that order (AdapNet++ RGB: ``model(rgb)``;
            the depth expert: ``model(depth)``; SSMA: ``model(rgb, depth)``, of two RGB branches ``model(rgb,
            rgb)``; stage 3: ``model(rgb, stereo, lidar, sparse)``), returning a dict with ``"out"``
            ``[B, C, H, W]`` logits or the logits themselves.
        inputs: the batch keys the network reads, in the order of its arguments (:data:`INPUTS`; a key may come
            twice; ``stereo``, ``lidar`` and ``sparse`` come together), e.g. ``("rgb",)`` or ``("rgb", "depth")``.
        encoding: the depth encoding the model was trained with (a ``depthseg.encodings.DepthEncoding``), needed
            when ``"depth"`` is an input.
        normalize_rgb: ``[H,W,3] uint8 -> [3,H,W] float32``, the training dataset's RGB normalisation (default:
            ``depthseg.encodings.normalise_rgb``, ImageNet statistics).
        device: where to run it.
        scale: the network sees the image resized by this factor (a model trained on downscaled frames); its
            logits are resized back (bilinear) before the argmax, depth maps are resized with nearest resampling.
        completion_maps: for SCADC's inputs: the dataset maps of ``stereo``, ``lidar`` and ``sparse`` as
            :func:`depthseg.segmentation.dataset.raw_map_path` names them, e.g. ``{"stereo": "depth/sgbm",
            "lidar": "depth/ipbasic", "sparse": "velodyne_raw"}``.
    """

    def __init__(self, model: torch.nn.Module, inputs: tuple[str, ...] = ("rgb",), encoding=None,
                 normalize_rgb=None, device: torch.device | str = "cpu", scale: float = 1.0,
                 completion_maps: dict[str, str] | None = None) -> None:
        if not scale > 0:
            raise ValueError(f"scale must be > 0, got {scale}")
        self.scale = float(scale)
        inputs = tuple(inputs)
        if not inputs or any(k not in INPUTS for k in inputs):
            raise ValueError(f"inputs {inputs!r}: expected keys of {', '.join(INPUTS)}")
        completion = [k for k in COMPLETION_MAPS if k in inputs]
        if completion and len(completion) != len(COMPLETION_MAPS):
            raise ValueError(f"inputs {inputs!r}: SCADC's {', '.join(COMPLETION_MAPS)} come together")
        if "depth" in inputs and encoding is None:
            raise ValueError("a depth model needs its depth encoding")
        if completion and sorted(completion_maps or {}) != sorted(COMPLETION_MAPS):
            raise ValueError(f"a stage-3 model needs the folders of {', '.join(COMPLETION_MAPS)}")
        self.completion_maps = dict(completion_maps or {})
        self.model = model.to(device).eval()
        self.inputs = inputs
        self.encoding = encoding
        if normalize_rgb is None and "rgb" in inputs:
            from depthseg.encodings import normalise_rgb as normalize_rgb
        self.normalize_rgb = normalize_rgb
        self.device = torch.device(device)
        self.info: dict = {}  # what the checkpoint says about the model (load_predictor fills it)

    @classmethod
    def from_segmenter(cls, segmenter: Segmenter, device: torch.device | str = "cpu") -> FramePredictor:
        """The predictor of a trained segmenter (:func:`depthseg.segmentation.checkpoint.load_segmenter`): its
        inputs, depth encoding and training scale (``augment.resize``); ``info`` holds what the evaluation records
        (step, architecture, modality, an SSMA's ``second_input``, the trained depth source, the training data and
        split)."""
        cfg, arch = segmenter.config, segmenter.architecture
        inputs = segmenter.inputs
        completion_maps = arch.completion_maps(cfg)
        predictor = cls(segmenter.model, inputs=inputs, encoding=segmenter.encoding if "depth" in inputs else None,
                        device=device, scale=cfg.augment.resize, completion_maps=completion_maps)
        predictor.info = {"step": segmenter.step, "arch": cfg.model.arch, "modality": segmenter.modality,
                          **arch.record(cfg), "backbone": cfg.model.backbone,
                          "depth_source": segmenter.depth_source or None, "completion_inputs": completion_maps,
                          "encoding": predictor.encoding_name,
                          "encoding_description": segmenter.encoding.describe() if "depth" in inputs else None,
                          "resize": cfg.augment.resize, "data": cfg.data.root, "train_split": cfg.data.train_split}
        return predictor

    @property
    def needs_depth(self) -> bool:
        return "depth" in self.inputs

    @property
    def encoding_name(self) -> str | None:
        return None if self.encoding is None else str(getattr(self.encoding, "name", self.encoding))

    @property
    def needs_completion_maps(self) -> bool:
        return "stereo" in self.inputs

    @torch.no_grad()
    def predict(self, rgb: np.ndarray, depth: np.ndarray | None = None,
                shape: tuple[int, int] | None = None, maps: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """``rgb [H,W,3] uint8`` and ``depth [C,H,W] float32`` (the encoded input, for a depth model) or ``maps``
        (stage 3: ``stereo``, ``lidar``, ``sparse`` ``[H,W]`` metres) -> ``[H,W] uint8`` train ids at the image's
        size (or ``shape``, nearest)."""
        images = {}
        if "rgb" in self.inputs:
            images["rgb"] = torch.as_tensor(np.asarray(self.normalize_rgb(rgb), np.float32))
        if self.needs_depth:
            if depth is None:
                raise DepthsegError(f"the model needs a {self.encoding_name} depth input (pass --depth)")
            images["depth"] = torch.as_tensor(np.asarray(depth, np.float32))
        if self.needs_completion_maps:
            if maps is None or sorted(maps) != sorted(COMPLETION_MAPS):
                raise DepthsegError(f"the model runs SCADC inside: it needs the {', '.join(COMPLETION_MAPS)} maps")
            images.update({k: torch.as_tensor(np.asarray(maps[k], np.float32))[None] for k in COMPLETION_MAPS})
        H, W = rgb.shape[:2]
        h, w = self.input_size((H, W))
        ph, pw = -h % STRIDE, -w % STRIDE
        batch = {}
        for name, t in images.items():
            if (h, w) != (H, W) and name == "rgb":
                t = nnf.interpolate(t[None], size=(h, w), mode="bilinear", align_corners=False)[0]
            elif (h, w) != (H, W) and t.shape[-2:] != (h, w):  # a depth input at the image size: nearest
                t = nnf.interpolate(t[None], size=(h, w), mode="nearest")[0]
            # the sparse lidar pads with "no return"; images and dense maps repeat their edge
            batch[name] = nnf.pad(t[None].to(self.device), (0, pw, 0, ph),
                                  mode="constant" if name == "sparse" else "replicate")
        logits = self.forward(batch)[:, :, :h, :w]
        target = tuple(shape) if shape is not None else (H, W)
        if logits.shape[-2:] != target:
            logits = nnf.interpolate(logits.float(), size=target, mode="bilinear", align_corners=False)
        return logits[0].argmax(0).to(torch.uint8).cpu().numpy()

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """``[B, C, h, w]`` logits of a batch ready for the network (``[B, *, h, w]`` tensors named as its inputs,
        ``h`` and ``w`` multiples of :data:`STRIDE`): the one place the predictor runs the network."""
        out = self.model(*(batch[name] for name in self.inputs))
        return out["out"] if isinstance(out, dict) else out

    def input_size(self, size: tuple[int, int]) -> tuple[int, int]:
        """``(H, W)`` the network sees for an image of ``size``."""
        return (max(1, round(size[0] * self.scale)), max(1, round(size[1] * self.scale)))

    def encode_depth(self, depth: np.ndarray, K: np.ndarray | None) -> np.ndarray:
        """``[C,H,W]`` network input of a depth map (``[H,W]`` metres) outside a dataset (``depthseg predict``)."""
        from depthseg.encodings import encode_depth

        return encode_depth(depth, K, self.encoding)

    def __call__(self, layout: DatasetLayout, frame_id: str, shape: tuple[int, int],
                 depth_source: str | None = None) -> np.ndarray:
        """A dataset frame's prediction at the label's ``shape`` (the evaluation's predictor)."""
        rgb = read_rgb(layout.image_2(frame_id))
        depth = maps = None
        if self.needs_completion_maps:
            from depthseg.segmentation.dataset import raw_map_hint, raw_map_path

            maps = {}
            for key, spec in self.completion_maps.items():
                path = raw_map_path(layout, spec, frame_id)
                if not path.is_file():
                    raise DepthsegError(f"{path}: {key} map not found ({raw_map_hint(layout, spec)})")
                maps[key] = read_depth_png(path)
        if self.needs_depth:
            if depth_source is None:
                raise DepthsegError(f"the model takes {self.encoding_name} depth: pass --depth SOURCE (a folder "
                                    f"under {layout.root / 'depth'})")
            from depthseg.encodings import depth_input

            warp = None
            if self.scale != 1.0:
                warp = functools.partial(_resize_depth, size=self.input_size(rgb.shape[:2]))
            depth = depth_input(layout, frame_id, depth_source, self.encoding, warp=warp)
        return self.predict(rgb, depth, shape, maps)


def _resize_depth(depth: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Nearest resize of a (filled) depth map to ``size`` (H, W), with K scaled alike (a depth_input warp)."""
    H, W = depth.shape
    out = cv2.resize(depth, (size[1], size[0]), interpolation=cv2.INTER_NEAREST)
    K = np.array(K, np.float64)
    K[0] *= size[1] / W
    K[1] *= size[0] / H
    return out, K


def no_depth_reason(segmenter: FramePredictor) -> str:
    """Why a depth input would not be used by ``segmenter`` (the start of ``--depth``'s one-line refusal)."""
    if segmenter.info.get("second_input") == "rgb":
        return "the model reads no depth (an SSMA whose second branch reads the image, fusion.second_input rgb)"
    return "the model reads RGB only"


def load_predictor(checkpoint: str | Path, device: str = "cpu") -> FramePredictor:
    """The :class:`FramePredictor` of a ``train-seg`` checkpoint (evaluate-seg's and predict's): the network of
    :func:`depthseg.segmentation.checkpoint.load_segmenter` with the inputs, depth encoding and scale its config
    says (:meth:`FramePredictor.from_segmenter`).

    Raises:
        DepthsegError: the checkpoint is missing, not a segmentation checkpoint, or its weights do not fit.
    """
    return FramePredictor.from_segmenter(load_segmenter(checkpoint, device=device), device=device)
