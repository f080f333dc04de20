"""ONNX export of trained models, with dynamic batch, height and width.

The registry :data:`EXPORTS` is a plain dict: model name -> spec function. A spec function takes a training
checkpoint (the engine's dict: ``model`` state dict, ``config`` dict, ...) and an optional builder hook
``build(config) -> nn.Module``, and returns an :class:`ExportSpec`: the model in eval mode with the weights loaded,
wrapped so that it returns tensors, example inputs, input/output names and the dynamic axes. Another model (SCADC)
joins by adding its line to the dict.

How a segmenter is built from a config belongs to ``depthseg.segmentation``; until the CLI passes that builder,
the default builder takes the keyword arguments of :func:`ssma.ssma` / :func:`ssma.adapnet_pp` from
``config["model"]`` (:data:`MODEL_KEY`), e.g. ``{"num_classes": 19, "backbone": "resnet50", "depth_channels": 3}``
(``weights`` is ignored: the checkpoint holds them).

This module imports torch only when a function runs, so that the command line starts without it.
"""

from __future__ import annotations

import dataclasses
import inspect
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from depthseg.errors import DepthsegError

if TYPE_CHECKING:
    import torch
    from torch import nn

#: the config section holding the segmenter builder's keyword arguments (default builder).
MODEL_KEY = "model"
#: default example size of the export and the check (the paper's 768x384); the exported graph is dynamic.
DEFAULT_SIZE = (384, 768)

Builder = Callable[[Mapping[str, Any]], "nn.Module"]


@dataclasses.dataclass(frozen=True)
class ExportSpec:
    """What :func:`export_onnx` needs to export one model.

    Attributes:
        module: eval-mode module; ``module(*inputs)`` returns a tensor or a tuple of tensors.
        input_channels: channels of each input (the example inputs are ``[B, C, H, W]``).
        input_names, output_names: ONNX names. description: one line for the user (model and size).
    """

    module: nn.Module
    input_channels: tuple[int, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    description: str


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


def _segmenter_kwargs(checkpoint: Mapping[str, Any], builder: Callable[..., Any]) -> dict[str, Any]:
    config = checkpoint.get("config")
    kwargs = config.get(MODEL_KEY) if isinstance(config, Mapping) else None
    if not isinstance(kwargs, Mapping):
        raise DepthsegError(f"the checkpoint's config has no '{MODEL_KEY}' section with the model's arguments")
    kwargs = {k: v for k, v in kwargs.items() if k != "weights"}
    known = set(inspect.signature(builder).parameters)
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise DepthsegError(f"config '{MODEL_KEY}' has keys {builder.__name__}() does not take: {', '.join(unknown)}"
                            f" (it takes {', '.join(sorted(known - {'weights'}))})")
    return dict(kwargs)


def _build_default_ssma(config: Mapping[str, Any]) -> nn.Module:
    import ssma

    return ssma.ssma(**_segmenter_kwargs({"config": config}, ssma.ssma))


def _build_default_adapnet(config: Mapping[str, Any]) -> nn.Module:
    import ssma

    return ssma.adapnet_pp(**_segmenter_kwargs({"config": config}, ssma.adapnet_pp))


def _load_weights(model: nn.Module, checkpoint: Mapping[str, Any]) -> None:
    state = checkpoint.get("model")
    if not isinstance(state, Mapping):
        raise DepthsegError("the checkpoint has no 'model' state dict")
    try:
        result = model.load_state_dict(state, strict=False)
    except RuntimeError as e:  # shape mismatches: torch's message runs over many lines
        lines = [ln.strip() for ln in str(e).splitlines() if "size mismatch" in ln]
        raise DepthsegError(f"the checkpoint's weights do not fit the model built from its config "
                            f"({lines[0] if lines else str(e).splitlines()[0]})") from None
    if result.missing_keys or result.unexpected_keys:
        parts = []
        if result.missing_keys:
            parts.append(f"{len(result.missing_keys)} missing, e.g. {result.missing_keys[0]}")
        if result.unexpected_keys:
            parts.append(f"{len(result.unexpected_keys)} unexpected, e.g. {result.unexpected_keys[0]}")
        raise DepthsegError(f"the checkpoint's weights do not fit the model built from its config "
                            f"({'; '.join(parts)})")


def _out_only(model: nn.Module, inputs: int, twice: bool = False) -> nn.Module:
    """``model`` returning only its ``"out"`` logits (eval mode has no auxiliary outputs), with ``inputs``
    positional tensor arguments (explicit, so that torch.export maps the dynamic shapes onto them); ``twice``: one
    input passed to a two-input model as both arguments."""
    from torch import nn

    class OneInput(nn.Module):
        def __init__(self, inner: nn.Module) -> None:
            super().__init__()
            self.inner = inner

        def forward(self, x):
            return self.inner(x)["out"]

    class TwoInputs(OneInput):
        def forward(self, x, y):
            return self.inner(x, y)["out"]

    class OneInputTwice(OneInput):
        def forward(self, x):
            return self.inner(x, x)["out"]

    return (OneInputTwice if twice else OneInput if inputs == 1 else TwoInputs)(model).eval()


def _reads_rgb_twice(config: Mapping[str, Any]) -> bool:
    """Whether a ``train-seg`` config is an SSMA whose second branch reads the image (``fusion.second_input: rgb``,
    the RGB-only control)."""
    fusion = config.get("fusion")
    return isinstance(fusion, Mapping) and fusion.get("second_input") == "rgb"


def ssma_spec(checkpoint: Mapping[str, Any], build: Builder | None = None) -> ExportSpec:
    """SSMA from a training checkpoint: inputs ``rgb [B, C_rgb, H, W]``, ``depth [B, C_depth, H, W]``; output
    ``out [B, classes, H, W]`` logits. An SSMA of two RGB branches (``fusion.second_input: rgb``) has the one input
    ``rgb``, fed to both branches inside the graph."""
    config = checkpoint.get("config") or {}
    model = (build or _build_default_ssma)(config)
    _load_weights(model, checkpoint)
    if _reads_rgb_twice(config):
        return ExportSpec(_out_only(model, 1, twice=True), (model.rgb_encoder.body.conv1.in_channels,), ("rgb",),
                          ("out",), _describe("SSMA of two RGB branches", model))
    channels = (model.rgb_encoder.body.conv1.in_channels, model.depth_encoder.body.conv1.in_channels)
    return ExportSpec(_out_only(model, 2), channels, ("rgb", "depth"), ("out",), _describe("SSMA", model))


def adapnet_spec(checkpoint: Mapping[str, Any], build: Builder | None = None) -> ExportSpec:
    """AdapNet++ from a training checkpoint: input ``image [B, C, H, W]``; output ``out [B, classes, H, W]``."""
    model = (build or _build_default_adapnet)(checkpoint.get("config") or {})
    _load_weights(model, checkpoint)
    return ExportSpec(_out_only(model, 1), (model.encoder.body.conv1.in_channels,), ("image",), ("out",),
                      _describe("AdapNet++", model))


def _describe(kind: str, model: nn.Module) -> str:
    return f"{kind}, {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters"


def scadc_spec(checkpoint: Mapping[str, Any], build: Builder | None = None) -> ExportSpec:
    """SCADC from a train-depth checkpoint (:mod:`depthseg.completion.export`): inputs ``stereo``, ``lidar``,
    ``sparse`` ``[B, 1, H, W]`` metres; outputs ``depth`` and ``confidence`` ``[B, 1, H, W]``."""
    from depthseg.completion.export import scadc_spec as spec  # torch only when it runs

    return spec(checkpoint, build)


#: model name -> spec function ``(checkpoint, build=None) -> ExportSpec``.
EXPORTS: dict[str, Callable[..., ExportSpec]] = {
    "ssma": ssma_spec,
    "adapnet": adapnet_spec,
    "scadc": scadc_spec,
}


def export_onnx(name: str, checkpoint: str | Path, out: str | Path, *, build: Builder | None = None,
                size: tuple[int, int] = DEFAULT_SIZE, check: bool = True, overwrite: bool = False,
                opset: int | None = None) -> ExportResult:
    """Export model ``name`` of a training checkpoint to ONNX (dynamic batch, height and width) at ``out``.

    The graph is traced at batch 2 and ``size`` (height, width). With ``check`` and onnxruntime installed, the
    ONNX model is run beside PyTorch at that shape and at batch 1 and an odd size (``size`` + (5, 3)), and a
    difference above ``1e-4 * max(1, max |logit|)`` is an error; the file is written (atomically) only after that.

    Raises:
        DepthsegError: unknown name, unreadable checkpoint, a config that does not build the model, an existing
            ``out`` without ``overwrite``, missing ONNX packages, or a failed check.
    """
    if name not in EXPORTS:
        raise DepthsegError(f"unknown model {name!r} to export; choose one of {', '.join(EXPORTS)}")
    out = Path(out)
    if out.exists() and not overwrite:
        raise DepthsegError(f"{out}: exists (use --overwrite to replace it)")
    if min(size) < 16:
        raise DepthsegError(f"export size {size[0]}x{size[1]} is too small (at least 16x16)")
    from depthseg.engine.checkpoint import load_checkpoint

    state = load_checkpoint(checkpoint)
    try:
        spec = EXPORTS[name](state, build)
    except DepthsegError as e:
        raise DepthsegError(f"{checkpoint}: {e}") from None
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
    with warnings.catch_warnings(), torch.no_grad():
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
