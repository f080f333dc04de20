"""Export a trained model to ONNX (dynamic batch, height and width), checked against PyTorch with onnxruntime.

The checkpoint is a training checkpoint (``model`` state dict and ``config``); the model is rebuilt from its
config, its weights loaded strictly. With onnxruntime installed the ONNX model is run beside PyTorch at the
export size and at an odd size, and the file is written only if they agree; without it the file is written and
the command says it was not checked. ONNX packages: ``pip install 'depthseg[onnx]'``.

examples:
  depthseg export ssma --checkpoint runs/ssma/checkpoints/best.pt --out ssma.onnx
  depthseg export adapnet --checkpoint runs/rgb/checkpoints/last.pt --out rgb.onnx --size 768x384
"""

from __future__ import annotations

import argparse

from depthseg.export import DEFAULT_SIZE, EXPORTS
from depthseg.geometry.image_size import SIZE_HELP, ImageSize, parse_size

HELP = "export a trained model (ssma, adapnet, ...) to ONNX, checked with onnxruntime"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", choices=list(EXPORTS), help="which model the checkpoint holds")
    p.add_argument("--checkpoint", required=True, help="training checkpoint (.pt)")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument("--size", default=str(ImageSize(width=DEFAULT_SIZE[1], height=DEFAULT_SIZE[0])), metavar="WxH",
                   help=f"size of the example input traced and checked, {SIZE_HELP} (default %(default)s; the "
                        f"graph stays dynamic)")
    p.add_argument("--no-check", action="store_true", help="skip the onnxruntime comparison")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")


def run(args: argparse.Namespace) -> int:
    from depthseg.export import export_onnx  # imports torch only here

    size = parse_size(args.size)
    result = export_onnx(args.model, args.checkpoint, args.out, size=size.hw,
                         check=not args.no_check, overwrite=args.overwrite)
    print(f"wrote {result.path} ({result.spec.description}; inputs "
          f"{', '.join(f'{n} [B,{c},H,W]' for n, c in zip(result.spec.input_names, result.spec.input_channels))})")
    if result.checked:
        shapes = " and ".join("x".join(map(str, s)) for s in result.check_shapes)
        print(f"onnxruntime matches PyTorch: max |diff| {result.max_abs_diff:.2e} at inputs {shapes}")
    else:
        print(result.note)
    return 0
