"""Depth sources (stereo, lidar completion, external maps, SCADC, the shuffled-depth control, folders assembled
from others), the maps' generation (``depthseg depth``) and depth evaluation (``depthseg evaluate-depth``)."""
