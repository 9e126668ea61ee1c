"""DOLO detector (torch, training and export only; the pipeline runs the ONNX file with onnxruntime)."""

from dolo.model.config import DEFAULT_ANCHORS, PRESETS, DoloConfig
from dolo.model.yolo import DoloModel, build_model

__all__ = ["DEFAULT_ANCHORS", "PRESETS", "DoloConfig", "DoloModel", "build_model"]
