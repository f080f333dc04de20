"""SCADC depth completion in the system: training samples from the dataset layout (:mod:`.data`), validation
metrics (:mod:`.metrics`), the engine task (:mod:`.task`) and the ONNX export spec (:mod:`.export`)."""
