"""SCADC: scene-completeness-aware depth completion (Wu & Neumann, ICASSP 2021). Pure model package.

``from scadc import SCADC, SCADCConfig, build_scadc, load_official_checkpoint``;
``out = model(stereo, lidar, sparse)`` with ``[B,1,H,W]`` metric maps returns ``out.depth``, ``out.stages``,
``out.confidence`` (M_lidar) and ``out.fused`` (D_f).
"""

from scadc.model import SCADC, SCADCConfig, SCADCOutput, build_scadc, fill_holes
from scadc.official import convert_official_state_dict, load_official_checkpoint

__all__ = ["SCADC", "SCADCConfig", "SCADCOutput", "build_scadc", "convert_official_state_dict", "fill_holes",
           "load_official_checkpoint"]
