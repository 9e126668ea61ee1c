"""DOLO at run time, onnxruntime only: the exported model's metadata and the detector."""
