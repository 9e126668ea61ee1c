"""The detect CLI's JSON, as typed structs: what `duckiefollow dolo detect -o preds.json` writes.

    {"model": "models/dolo.onnx", "format": "dolo-onnx/1", "input_hw": [256, 320],
     "conf_threshold": 0.25, "iou_threshold": 0.45,
     "images": [{"image": "frame.jpg", "width": 640, "height": 480, "detections": [
         {"class": "duckiebot", "class_id": 0, "score": 0.93, "box": [x0, y0, x1, y1],
          "distance_m": 0.52, "bearing_rad": 0.11, "yaw_rad": -0.05,
          "distance_bin": 2, "rotation_bin": 2,
          "distance_probs": [5 floats], "rotation_probs": [5 floats]}]}],
     "errors": [{"image": "broken.jpg", "error": "cannot read image broken.jpg"}]}

box: pixels of the input image (not the model's letterboxed input). distance_m: ground plane, camera to
the object's centre (as the dataset labels it). bearing_rad: direction of the box centre's ray on the
ground plane, + left. yaw_rad: the object's heading relative to the camera's, + left, in (-pi, pi].
Bins: ``shared.bins`` (distance 0 very close .. 4 very far; rotation 0 very left .. 4 very right);
each bin is the argmax of its probabilities, which sum to 1. Detections are best first.
"""

from __future__ import annotations

import msgspec

FORMAT_KEYS = ("model", "format", "input_hw", "conf_threshold", "iou_threshold", "images", "errors")


class Detection(msgspec.Struct, forbid_unknown_fields=True):
    class_name: str = msgspec.field(name="class")
    class_id: int
    score: float
    box: list[float]  # x0, y0, x1, y1
    distance_m: float
    bearing_rad: float
    yaw_rad: float
    distance_bin: int
    rotation_bin: int
    distance_probs: list[float]
    rotation_probs: list[float]


class ImageResult(msgspec.Struct, forbid_unknown_fields=True):
    image: str
    width: int
    height: int
    detections: list[Detection]


class ImageError(msgspec.Struct, forbid_unknown_fields=True):
    image: str
    error: str


class Predictions(msgspec.Struct, forbid_unknown_fields=True):
    model: str
    format: str
    input_hw: list[int]
    conf_threshold: float
    iou_threshold: float
    images: list[ImageResult]
    errors: list[ImageError]
