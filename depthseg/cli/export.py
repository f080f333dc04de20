"""Export a trained model to ONNX (dynamic batch, height and width), checked against PyTorch with onnxruntime.

The checkpoint is a training checkpoint: ``train-seg``'s for ``adapnet`` and ``ssma``, ``train-depth``'s for
``scadc``; the model is rebuilt from its config by the model's own loader, its weights loaded strictly. For
``psmnet`` and ``ssdc`` it is the released file (PSMNet's ``pretrained_model_KITTI2015.tar``, SSDC's
``model_best.pth.tar``), read by the loader of the ``psmnet`` and ``ssdc`` depth sources. With
onnxruntime installed the ONNX model is run beside PyTorch at the export size and at an odd size, and the file is
written only if they agree; without it the file is written and the command says it was not checked. The inputs
are what the network sees: adapnet and ssma take the normalised image ``rgb`` and/or the encoded ``depth``
[B,C,H,W] (as the checkpoint's config encodes it) and give ``out`` logits [B,19,H,W]; scadc takes ``stereo``,
``lidar``, ``sparse`` [B,1,H,W] metres and gives ``depth`` and ``confidence``; psmnet takes ``left`` and
``right`` [B,3,H,W] normalised as the official code (/255, ImageNet mean and std) and gives ``disparity``
[B,1,H,W] pixels (``--maxdisp``, default 192, and ``--align-corners``, default 1: the KITTI releases; 0 for the
2021 SceneFlow model); ssdc takes ``rgb`` [B,3,H,W] 0..255 and
``sparse`` [B,1,H,W] metres and gives ``depth`` [B,1,H,W] metres. ONNX packages: ``pip install 'depthseg[onnx]'``.

examples:
  depthseg export ssma --checkpoint runs/demo/train/ssma_scadc/checkpoints/best.pt --out ssma.onnx
  depthseg export adapnet --checkpoint runs/rgb/checkpoints/last.pt --out rgb.onnx --size 768x384
  depthseg export psmnet --checkpoint weights/pretrained_model_KITTI2015.tar --out psmnet.onnx --size 1242x375
  depthseg export psmnet --checkpoint weights/sceneflow.tar --align-corners 0 --out psmnet_sf.onnx
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

from depthseg.export import DEFAULT_SIZE, ExportSpec, SpecFunction
from depthseg.geometry.image_size import SIZE_HELP, ImageSize, parse_size

HELP = ("export a trained model (ssma, adapnet, scadc) or a released input network (psmnet, ssdc) to ONNX, "
        "checked with onnxruntime")


# each family's spec imports torch: only when the command runs
def _adapnet(checkpoint: Path) -> ExportSpec:
    from depthseg.segmentation.export import adapnet_spec

    return adapnet_spec(checkpoint)


def _ssma(checkpoint: Path) -> ExportSpec:
    from depthseg.segmentation.export import ssma_spec

    return ssma_spec(checkpoint)


def _scadc(checkpoint: Path) -> ExportSpec:
    from depthseg.completion.export import scadc_spec

    return scadc_spec(checkpoint)


def _psmnet(checkpoint: Path, **options) -> ExportSpec:
    from depthseg.depth.network_export import psmnet_spec

    return psmnet_spec(checkpoint, **options)


def _ssdc(checkpoint: Path) -> ExportSpec:
    from depthseg.depth.network_export import ssdc_spec

    return ssdc_spec(checkpoint)


#: the options of one model (``--maxdisp``, ``--align-corners``): model -> argparse dests
MODEL_OPTIONS = {"psmnet": ("maxdisp", "align_corners")}

#: the registry of exportable models: name -> spec of a checkpoint (``depthseg.segmentation.export``,
#: ``depthseg.completion.export``, ``depthseg.depth.network_export``).
EXPORTS: dict[str, SpecFunction] = {"ssma": _ssma, "adapnet": _adapnet, "scadc": _scadc, "psmnet": _psmnet,
                                    "ssdc": _ssdc}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", choices=list(EXPORTS), help="which model the checkpoint holds")
    p.add_argument("--checkpoint", required=True,
                   help="training checkpoint (.pt); for psmnet and ssdc the released file")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument("--size", default=str(ImageSize(width=DEFAULT_SIZE[1], height=DEFAULT_SIZE[0])), metavar="WxH",
                   help=f"size of the example input traced and checked, {SIZE_HELP} (default %(default)s; the "
                        f"graph stays dynamic; adapnet and ssma: multiples of 16)")
    p.add_argument("--maxdisp", type=int, metavar="N",
                   help="psmnet: the checkpoint's disparity range, a multiple of 4 (default 192, the releases')")
    p.add_argument("--align-corners", choices=("0", "1"),
                   help="psmnet: 1 (default) for the KITTI models, 0 for the 2021 SceneFlow model")
    p.add_argument("--no-check", action="store_true", help="skip the onnxruntime comparison")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")


def run(args: argparse.Namespace) -> int:
    from depthseg.export import export_onnx  # imports torch only here

    size = parse_size(args.size)
    given = {"maxdisp": args.maxdisp,
             "align_corners": None if args.align_corners is None else args.align_corners == "1"}
    given = {k: v for k, v in given.items() if v is not None}
    foreign = [k for k in given if k not in MODEL_OPTIONS.get(args.model, ())]
    if foreign:
        flags = ", ".join("--" + k.replace("_", "-") for k in foreign)
        owners = ", ".join(m for m, names in MODEL_OPTIONS.items() if set(foreign) <= set(names))
        print(f"depthseg export {args.model}: {flags} apply to {owners} only", file=sys.stderr)
        return 2
    spec_fn = functools.partial(EXPORTS[args.model], **given) if given else EXPORTS[args.model]
    result = export_onnx(spec_fn, args.checkpoint, args.out, size=size.hw,
                         check=not args.no_check, overwrite=args.overwrite)
    print(f"wrote {result.path} ({result.spec.description}; inputs "
          f"{', '.join(f'{n} [B,{c},H,W]' for n, c in zip(result.spec.input_names, result.spec.input_channels))})")
    if result.checked:
        shapes = " and ".join("x".join(map(str, s)) for s in result.check_shapes)
        print(f"onnxruntime matches PyTorch: max |diff| {result.max_abs_diff:.2e} at inputs {shapes}")
    else:
        print(result.note)
    return 0
