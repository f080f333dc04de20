"""SCADC's two input maps: one name each and one default each, which every config, source and pipeline reads.

* ``stereo``: the folder under ``depth/`` holding D_stereo, a stereo depth map (default :data:`DEFAULT_STEREO`);
* ``lidar``: the folder holding D_lidar, a lidar-completion map (default :data:`DEFAULT_LIDAR`).

The same two names are the keys ``data.stereo`` / ``data.lidar`` of a SCADC training
(:class:`depthseg.completion.data.ScadcDataConfig`) and ``joint.stereo`` / ``joint.lidar`` of stage 3
(:class:`depthseg.segmentation.config.JointConfig`), the ``scadc`` source's options (``scadc:...,stereo=NAME``) and
``stages.stereo`` / ``stages.lidar`` of ``configs/kitti.yaml`` (there a source spec, whose folder the others then
name). The defaults are the built-in sources, which need no download (the paper's PSMNet and SSDC maps are named
explicitly, as ``configs/scadc_kitti.yaml`` does).
"""

from __future__ import annotations

DEFAULT_STEREO = "sgbm"
DEFAULT_LIDAR = "ipbasic"
