"""depthseg: scene-completeness-aware RGB-D semantic segmentation for driving scenes.

The system around the two model packages, ``scadc`` (depth completion) and ``ssma`` (AdapNet++ and SSMA
segmenters), which never import it. Its subpackages, in the direction data flows (each imports only those before
it; ``tests/test_import_layers.py`` holds the order and checks it):

- :mod:`depthseg.io`: KITTI file readers and writers (no torch); :mod:`depthseg.geometry`: lidar projection,
  disparity <-> depth, the lower and upper scene; :mod:`depthseg.parallel`: the tools' one process pool;
- :mod:`depthseg.data`: dataset import (``match-raw``, ``import-dc``, ``import-cityscapes``, ``add-gt``) and the
  dataset layout every later stage reads; :mod:`depthseg.synth`: a synthetic world in KITTI's layout;
  :mod:`depthseg.engine`: the training engine (it knows no task);
- :mod:`depthseg.completion`: SCADC's training task; :mod:`depthseg.depth`: depth sources (SGBM, IP-Basic,
  external maps, SCADC, controls) and depth evaluation; :mod:`depthseg.encodings`: depth as a network input (HHA,
  JET);
- :mod:`depthseg.segmentation`: the segmenters' data, tasks, evaluation and prediction;
  :mod:`depthseg.report`: the comparison report; :mod:`depthseg.export`: ONNX export;
- :mod:`depthseg.pipeline`: the paper's experiment as resumable stages (``demo``, ``run``);
  :mod:`depthseg.cli`: the ``depthseg`` command.
"""

__version__ = "0.1.0"
