"""Run a trained segmenter on frames: the thin glue between a checkpoint and the evaluation or prediction code.

A :class:`Segmenter` wraps the model a checkpoint rebuilds (``depthseg.segmentation.build.model_from_checkpoint``)
and predicts ``[H, W]`` train ids for an RGB image and, for an RGB-D model, its depth input (the one
``depthseg.encodings.depth_input`` function). The image is padded to a multiple of the network's stride, and the
logits are cropped back and resized (nearest) to the label's size.

:class:`SavedPredictions` is the other predictor: PNGs of train ids written earlier (``evaluate-seg --predictions``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError
from depthseg.io.images import read_rgb
from depthseg.segmentation.evaluate import PRED_DIR, read_train_ids, resize_nearest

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


class Segmenter:
    """A model in eval mode that maps an image (and depth input) to train ids.

    Args:
        model: ``model(rgb)`` (AdapNet++) or ``model(rgb, depth)`` (SSMA, ``needs_depth``) returning a dict with
            ``"out"`` ``[B, C, H, W]`` logits or the logits themselves.
        device: where to run it.
        encoding: the depth encoding the model was trained on (``jet``, ``hha``, ``depth``), None for RGB only.
        normalize: ``rgb [3,H,W] float 0..1 -> network input`` (the training dataset's normalisation).
    """

    def __init__(self, model: torch.nn.Module, device: torch.device | str = "cpu", encoding: str | None = None,
                 normalize=None) -> None:
        self.model = model.to(device).eval()
        self.device = torch.device(device)
        self.encoding = encoding
        self.normalize = normalize

    @property
    def needs_depth(self) -> bool:
        return self.encoding is not None

    @torch.no_grad()
    def predict(self, rgb: np.ndarray, depth: np.ndarray | None = None,
                shape: tuple[int, int] | None = None) -> np.ndarray:
        """``rgb [H,W,3] uint8``, ``depth [C,H,W] float32`` (the encoded input) -> ``[H,W] uint8`` train ids
        (resized to ``shape`` when given)."""
        x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div(255)
        if self.normalize is not None:
            x = self.normalize(x)
        inputs = [x]
        if self.needs_depth:
            if depth is None:
                raise DepthsegError(f"the model needs a {self.encoding} depth input (pass --depth SOURCE)")
            inputs.append(torch.as_tensor(np.asarray(depth, np.float32)))
        H, W = x.shape[-2:]
        ph, pw = -H % STRIDE, -W % STRIDE
        batch = [torch.nn.functional.pad(t[None].to(self.device), (0, pw, 0, ph), mode="replicate") for t in inputs]
        out = self.model(*batch)
        logits = out["out"] if isinstance(out, dict) else out
        pred = logits[0, :, :H, :W].argmax(0).to(torch.uint8).cpu().numpy()
        return pred if shape is None else resize_nearest(pred, shape)

    def __call__(self, layout: DatasetLayout, frame_id: str, shape: tuple[int, int],
                 depth_source: str | None = None) -> np.ndarray:
        rgb = read_rgb(layout.image_2(frame_id))
        depth = None
        if self.needs_depth:
            depth = depth_input_of(layout, frame_id, depth_source, self.encoding)
        return self.predict(rgb, depth, shape)


def depth_input_of(layout: DatasetLayout, frame_id: str, source: str | None, encoding: str) -> np.ndarray:
    """The network's depth input for a dataset frame, through the seg branch's single depth-input function."""
    if source is None:
        raise DepthsegError(f"the model takes {encoding} depth: pass --depth SOURCE (a folder under "
                            f"{layout.root / 'depth'})")
    from depthseg.encodings import depth_input

    return depth_input(layout, frame_id, source, encoding)


def load_segmenter(checkpoint: str | Path, device: str = "cpu") -> Segmenter:
    """Rebuild a trained segmenter from a training checkpoint.

    Raises:
        DepthsegError: the checkpoint is missing or not a segmentation checkpoint.
    """
    path = Path(checkpoint)
    if not path.is_file():
        raise DepthsegError(f"{path}: checkpoint not found")
    try:
        from depthseg.segmentation.build import model_from_checkpoint
    except ImportError as e:  # the segmentation training code (seg branch) is not installed in this tree
        raise DepthsegError(f"{path}: this build has no segmentation model builder ({e})") from None
    built = model_from_checkpoint(path)
    model, encoding, normalize = built, None, None
    if isinstance(built, tuple):  # (model, info) where info names the depth encoding and the normalisation
        model, info = built
        encoding = getattr(info, "encoding", None) or (info.get("encoding") if isinstance(info, dict) else None)
        normalize = getattr(info, "normalize", None)
    return Segmenter(model, device=device, encoding=encoding, normalize=normalize)
