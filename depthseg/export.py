"""ONNX export of a trained model, with dynamic batch, height and width, checked against PyTorch with onnxruntime.

This module knows no model: a model family gives an :class:`ExportSpec` (the model in eval mode with its weights
loaded, wrapped to take one ``[B, C, H, W]`` tensor argument per input and return tensors, with the input and
output names), from its own checkpoint loader: the segmenters' in :mod:`depthseg.segmentation.export`, SCADC's in
:mod:`depthseg.completion.export`. :func:`export_onnx` traces it, checks it and writes the file; the registry of
exportable models (name -> spec function) is the command's, :mod:`depthseg.cli.export`.

This module imports torch only when a function runs, so that the command line starts without it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from depthseg.errors import DepthsegError

if TYPE_CHECKING:
    import torch
    from torch import nn

#: default example size of the export and the check (the paper's 768x384); the exported graph is dynamic.
DEFAULT_SIZE = (384, 768)


@dataclasses.dataclass(frozen=True)
class ExportSpec:
    """What :func:`export_onnx` needs to export one model.

    Attributes:
        module: eval-mode module with one positional tensor argument per input; ``module(*inputs)`` returns a
            tensor or a tuple of tensors.
        input_channels: channels of each input (the example inputs are ``[B, C, H, W]``).
        input_names, output_names: ONNX names. description: one line for the user (model and size).
        trace_multiple: the traced height and width must be multiples of this (the exported graph takes any size;
            torch.export fails to keep the padding of a segmenter dynamic when traced at another size).
        example: ``example(batch, height, width, generator)`` -> plausible inputs of the model (one tensor per
            input) for the trace and the check; None: standard normal ``[B, C, H, W]`` tensors.
        size_oblivious: trace with torch's ``backed_size_oblivious`` (no dynamic size is taken to be 1), for a
            network whose inner sizes are 1 at some input sizes and more at others (PSMNet's 64x64 pooling):
            torch.export would otherwise specialise the graph to the traced case.
    """

    module: nn.Module
    input_channels: tuple[int, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    description: str
    trace_multiple: int = 1
    example: Callable[[int, int, int, torch.Generator], tuple[torch.Tensor, ...]] | None = None
    size_oblivious: bool = False


#: a model family's spec of a checkpoint: ``spec(checkpoint path) -> ExportSpec``; raises DepthsegError (naming the
#: file) for a checkpoint that is not one of the family's.
SpecFunction = Callable[[Path], ExportSpec]


@dataclasses.dataclass(frozen=True)
class ExportResult:
    """Outcome of :func:`export_onnx`.

    Attributes:
        path: the written file. spec: the exported model's spec.
        checked: whether onnxruntime reproduced PyTorch's outputs. max_abs_diff: largest difference seen (checked).
        check_shapes: input shapes of the check. note: why it was not checked.
    """

    path: Path
    spec: ExportSpec
    checked: bool
    max_abs_diff: float | None = None
    check_shapes: tuple[tuple[int, ...], ...] = ()
    note: str = ""


def describe(kind: str, module: nn.Module) -> str:
    """``"<kind>, <N> M parameters"``: an :attr:`ExportSpec.description`."""
    return f"{kind}, {sum(p.numel() for p in module.parameters()) / 1e6:.2f} M parameters"


def export_onnx(spec_of: SpecFunction, checkpoint: str | Path, out: str | Path, *,
                size: tuple[int, int] = DEFAULT_SIZE, check: bool = True, overwrite: bool = False,
                opset: int | None = None) -> ExportResult:
    """Export the model ``spec_of`` makes of a checkpoint to ONNX (dynamic batch, height and width) at ``out``.

    The graph is traced at batch 2 and ``size`` (height, width). With ``check`` and onnxruntime installed, the
    ONNX model is run beside PyTorch at that shape and at batch 1 and an odd size (``size`` + (5, 3)), and a
    difference above ``1e-4 * max(1, max |logit|)`` is an error; the file is written (atomically) only after that.

    Raises:
        DepthsegError: an existing ``out`` without ``overwrite`` (said before the checkpoint is read), a size below
            16 or not a multiple of the spec's ``trace_multiple``, a checkpoint ``spec_of`` refuses, missing ONNX
            packages, or a failed check.
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise DepthsegError(f"{out}: exists (use --overwrite to replace it)")
    if min(size) < 16:
        raise DepthsegError(f"export size {size[1]}x{size[0]} (WxH) is too small (at least 16x16)")
    spec = spec_of(Path(checkpoint))
    m = spec.trace_multiple
    if size[0] % m or size[1] % m:
        fit = f"{-(-size[1] // m) * m}x{-(-size[0] // m) * m}"
        raise DepthsegError(f"--size {size[1]}x{size[0]}: the {spec.description.split(',')[0]} is traced at a height "
                            f"and width that are multiples of {m}, e.g. {fit} (the exported graph takes any size)")
    data = _to_onnx(spec, size, opset)
    if check:
        result = _check(spec, data, size, out)
    else:
        result = ExportResult(out, spec, checked=False, note="not checked (--no-check)")
    from depthseg.io.atomic import atomic_write_bytes

    atomic_write_bytes(out, data)
    return result


def _example(spec: ExportSpec, batch: int, h: int, w: int, seed: int) -> tuple[torch.Tensor, ...]:
    import torch

    g = torch.Generator().manual_seed(seed)
    if spec.example is not None:
        return tuple(spec.example(batch, h, w, g))
    return tuple(torch.randn(batch, c, h, w, generator=g) for c in spec.input_channels)


def _to_onnx(spec: ExportSpec, size: tuple[int, int], opset: int | None) -> bytes:
    import torch

    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError as e:
        raise DepthsegError(f"ONNX export needs onnx and onnxscript ({e.name} is missing): "
                            "pip install 'depthseg[onnx]'") from None
    dims = {0: torch.export.Dim("batch", min=1, max=1024), 2: torch.export.Dim("height", min=16, max=8192),
            3: torch.export.Dim("width", min=16, max=8192)}
    from torch.fx.experimental import _config as shape_config

    oblivious = shape_config.patch(backed_size_oblivious=True) if spec.size_oblivious else contextlib.nullcontext()
    with warnings.catch_warnings(), torch.no_grad(), oblivious:
        warnings.filterwarnings("ignore", message=".*axis name.*will not be used.*")
        program = torch.onnx.export(
            spec.module, _example(spec, 2, *size, seed=0), input_names=list(spec.input_names),
            output_names=list(spec.output_names), dynamic_shapes=tuple(dims for _ in spec.input_names),
            dynamo=True, verbose=False, opset_version=opset)
    return program.model_proto.SerializeToString()


def _check(spec: ExportSpec, data: bytes, size: tuple[int, int], out: Path) -> ExportResult:
    try:
        import onnxruntime as ort
    except ImportError:
        return ExportResult(out, spec, checked=False, note="onnxruntime is not installed: not checked")
    import torch

    session = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    worst, shapes = 0.0, []
    for batch, (h, w) in ((2, size), (1, (size[0] + 5, size[1] + 3))):
        inputs = _example(spec, batch, h, w, seed=1)
        with torch.no_grad():
            expected = spec.module(*inputs)
        expected = expected if isinstance(expected, tuple) else (expected,)
        got = session.run(list(spec.output_names), {n: t.numpy() for n, t in zip(spec.input_names, inputs)})
        for e, g in zip(expected, got):
            if tuple(g.shape) != tuple(e.shape):
                raise DepthsegError(f"onnxruntime gives shape {tuple(g.shape)}, PyTorch {tuple(e.shape)} "
                                    f"at input {tuple(inputs[0].shape)}: not written")
            diff = float((torch.from_numpy(g) - e).abs().max())
            tolerance = 1e-4 * max(1.0, float(e.abs().max()))
            if diff > tolerance:
                raise DepthsegError(f"onnxruntime differs from PyTorch by {diff:.3g} (> {tolerance:.3g}) at input "
                                    f"{tuple(inputs[0].shape)}: not written")
            worst = max(worst, diff)
        shapes.append(tuple(inputs[0].shape))
    return ExportResult(out, spec, checked=True, max_abs_diff=worst, check_shapes=tuple(shapes))
