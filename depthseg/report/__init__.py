"""The RGB vs RGB-D comparison report (``depthseg compare``), built from ``evaluate-seg`` folders."""
