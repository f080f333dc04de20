"""The segmenters' ONNX export specs (``depthseg export adapnet|ssma``), over the one checkpoint loader.

:func:`segmenter_spec` loads a ``train-seg`` checkpoint with :func:`depthseg.segmentation.checkpoint.load_segmenter`
and wraps the network so that it takes one ``[B, C, H, W]`` tensor per input it reads (``rgb``, ``depth``: the
names of its batch keys, :meth:`~depthseg.segmentation.architectures.Architecture.inputs`) and returns ``out``
``[B, classes, H, W]`` logits. An SSMA of two RGB branches (``fusion.second_input: rgb``) has the one input
``rgb``, fed to both branches inside the graph. The inputs are what the network sees: a normalised image (ImageNet
mean and std) and the encoded depth (``depth.name``), at the size the network runs at.

Only the names below import torch, inside the functions, so that the command line can list them without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from depthseg.errors import DepthsegError
from depthseg.export import ExportSpec, describe

if TYPE_CHECKING:
    from torch import nn

#: what each export name holds: ``model.arch``
ARCH_OF = {"adapnet": "adapnet_pp", "ssma": "ssma"}


def _logits_module(model: nn.Module, inputs: tuple[str, ...], names: tuple[str, ...]) -> nn.Module:
    """``model`` as ONNX sees it: one positional tensor argument per name of ``names`` (explicit, so that
    torch.export maps the dynamic shapes onto them), the network called with ``inputs`` (names, in its argument
    order; a name may come twice), returning its ``out`` logits (eval mode has no auxiliary outputs)."""
    from torch import nn

    class Logits(nn.Module):
        def __init__(self, inner: nn.Module) -> None:
            super().__init__()
            self.inner = inner

        def _run(self, *tensors):
            batch = dict(zip(names, tensors))
            return self.inner(*(batch[k] for k in inputs))["out"]

    class OneInput(Logits):
        def forward(self, x):
            return self._run(x)

    class TwoInputs(Logits):
        def forward(self, x, y):
            return self._run(x, y)

    wrappers = {1: OneInput, 2: TwoInputs}
    if len(names) not in wrappers:
        raise DepthsegError(f"no ONNX wrapper for a network of {len(names)} inputs ({', '.join(names)})")
    return wrappers[len(names)](model).eval()


def segmenter_spec(checkpoint: str | Path, name: str) -> ExportSpec:
    """The :class:`~depthseg.export.ExportSpec` of a ``train-seg`` checkpoint exported as ``name`` (a key of
    :data:`ARCH_OF`).

    Raises:
        DepthsegError: see :func:`~depthseg.segmentation.checkpoint.load_segmenter`; a checkpoint of another
            architecture than ``name`` (naming the export name that fits, if any).
    """
    from depthseg.segmentation.checkpoint import load_segmenter  # imports torch

    segmenter = load_segmenter(checkpoint)
    cfg, arch = segmenter.config, segmenter.architecture
    if arch.name != ARCH_OF[name]:
        other = [n for n, a in ARCH_OF.items() if a == arch.name]
        fix = (f"export it as `depthseg export {other[0]}`" if other else
               f"export takes {' and '.join(sorted(set(ARCH_OF.values())))} checkpoints")
        raise DepthsegError(f"{checkpoint}: its model.arch is {arch.name} ({arch.title}), not {ARCH_OF[name]}; {fix}")
    inputs, channels = segmenter.inputs, arch.input_channels(cfg)
    names = tuple(dict.fromkeys(inputs))  # each input once, in the network's order
    what = arch.title if len(names) == len(inputs) else f"{arch.title} reading {' and '.join(inputs)}"
    from ssma.models import MULTIPLE  # inputs are padded to multiples of 16 inside

    return ExportSpec(_logits_module(segmenter.model, inputs, names),
                      tuple(channels[inputs.index(n)] for n in names), names, ("out",),
                      describe(f"{what}, step {segmenter.step}", segmenter.model), trace_multiple=MULTIPLE)


def adapnet_spec(checkpoint: Path) -> ExportSpec:
    """``depthseg export adapnet``: an AdapNet++ checkpoint; input ``rgb`` or ``depth`` (what it reads)."""
    return segmenter_spec(checkpoint, "adapnet")


def ssma_spec(checkpoint: Path) -> ExportSpec:
    """``depthseg export ssma``: an SSMA checkpoint; inputs ``rgb`` and ``depth`` (of two RGB branches: ``rgb``)."""
    return segmenter_spec(checkpoint, "ssma")
