"""ONNX export of SCADC (dynamic batch, H, W) checked against PyTorch with onnxruntime (a test extra; skipped
when onnx, onnxscript or onnxruntime is missing). About 30 s on 2 busy cores: marked slow."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from depthseg.completion.export import example_inputs, scadc_onnx_parts
from scadc import SCADCConfig, build_scadc

pytest.importorskip("onnx")
pytest.importorskip("onnxscript")
ort = pytest.importorskip("onnxruntime")


@pytest.mark.slow
def test_onnx_matches_pytorch_at_other_sizes():
    cfg = SCADCConfig(width=4, apc_width=4, stages=2, confidence="sigmoid", residual_heads=True)
    torch.manual_seed(0)
    checkpoint = {"config": {"model": cfg.to_dict()}, "model": build_scadc(cfg).state_dict()}
    module, _, names, _ = scadc_onnx_parts(checkpoint)
    dims = {0: torch.export.Dim("batch", min=1, max=64), 2: torch.export.Dim("height", min=16, max=4096),
            3: torch.export.Dim("width", min=16, max=4096)}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(module, example_inputs(1, 32, 48), input_names=list(names),
                                    output_names=["depth", "confidence"], dynamic_shapes=tuple(dims for _ in names),
                                    dynamo=True, verbose=False)
    session = ort.InferenceSession(program.model_proto.SerializeToString(), providers=["CPUExecutionProvider"])
    for shape in ((1, 32, 48), (2, 37, 53)):  # the second is not a multiple of 4: padded and cropped inside
        x = example_inputs(*shape, seed=1)
        with torch.no_grad():
            ref = module(*x)
        got = session.run(None, {n: t.numpy() for n, t in zip(names, x)})
        for g, r in zip(got, ref):
            assert g.shape == tuple(r.shape)
            assert np.abs(g - r.numpy()).max() <= 1e-4 * max(1.0, float(r.abs().max()))
