"""The main job: the paper's experiment as a pipeline of ``depthseg`` commands (:mod:`.stages`), on the synthetic
default world (``depthseg demo``, :mod:`.demo`) or on real KITTI folders (``depthseg run``, :mod:`.kitti`), with
its summary and report (:mod:`.summary`)."""
