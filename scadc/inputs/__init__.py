"""The networks whose maps SCADC's paper fuses: PSMNet stereo and SSDC lidar completion. Pure torch.

Each module re-implements the official network (same function, same state_dict keys without ``module.``) and
loads the released checkpoint as it is distributed::

    from scadc.inputs.psmnet import load_official_checkpoint   # pretrained_model_KITTI2015.tar
    from scadc.inputs.ssdc import load_official_checkpoint     # model_best.pth.tar

Both give an eval-mode ``nn.Module``; ``optimize_for_inference(model)`` returns a new, inference-only module
(``train()`` raises) with BatchNorm folded into the convolutions (the input untouched), as in ``scadc`` and ``ssma``.
"""
