"""Dataset tooling and the canonical on-disk layout (:mod:`.layout`): the importers ``match-raw`` (KITTI Semantics x
KITTI Raw), ``import-dc`` (KITTI Depth Completion) and ``import-cityscapes`` on one skeleton (:mod:`.importer`),
``add-gt``, the splits by drive (:mod:`.splits`) and the frame calibration record (:mod:`.calib`)."""
