"""The metadata an exported DOLO model carries, as one JSON document under the ONNX key ``dolo``.

Everything a consumer needs beyond the graph: class names, the bins' edges and labels, the input size,
strides and anchors, where each quantity sits in the output, the ordinal head kind (and the trained
cutpoints for the cumulative link model), the preprocessing, the training camera (for bearings), and
where the model came from (training commands, dataset and its labels hash, epochs, training time).
onnxruntime reads it as ``session.get_modelmeta().custom_metadata_map["dolo"]``.
"""

from __future__ import annotations

import json

from shared import bins

KEY = "dolo"
FORMAT = "dolo-onnx/1"
PREPROCESSING = {
    "color": "RGB",
    "resize": "letterbox: scale min(H/h, W/w), aspect kept, cv2.INTER_AREA when shrinking, centred",
    "pad_value": 114,
    "scale": "pixel / 255",
    "layout": "NCHW float32, batch 1",
}
OUTPUT = ("pred (1, N, no): per anchor x, y, w, h (input pixels), objectness and class probabilities, then the raw "
          "distance and rotation heads (CE logits or the CLM latent f), log distance in metres, sin and cos of the "
          "observation angle (yaw relative to the line of sight: yaw = atan2(sin, cos) + bearing of the box centre); "
          "score = objectness x class probability; NMS is outside the graph")
# The yaw channels hold the observation angle (yaw relative to the line of sight): yaw = it + bearing.
LINE_OF_SIGHT = "line_of_sight"
REQUIRED = ("format", "names", "input_hw", "strides", "anchors", "layout", "ordinal", "camera")


class ModelError(Exception):
    """The model file is missing, unreadable or not a DOLO export; the text says which."""


def bins_meta() -> dict:
    return {"distance": {"edges_m": list(bins.DISTANCE_EDGES_M), "labels": list(bins.DISTANCE_LABELS)},
            "rotation": {"edges_deg": list(bins.ROTATION_EDGES_DEG), "labels": list(bins.ROTATION_LABELS),
                         "convention": "relative yaw + left; |yaw| beyond 30 deg (wrap to +-180 first) is the "
                                       "extreme bin of its sign"}}


def build(cfg: dict, layout: dict, head_meta: dict, camera: dict, training: dict) -> dict:
    """The document for a model of config ``cfg`` (``DoloConfig.to_dict``)."""
    doc = {"format": FORMAT, "names": list(cfg["names"]), "input_hw": list(cfg["input_hw"]),
           "strides": list(cfg["strides"]), "anchors": cfg["anchors"],
           "layout": {k: [s.start, s.stop] for k, s in layout.items()}, "bins": bins_meta(),
           "preprocessing": PREPROCESSING, "output": OUTPUT, "camera": camera, "training": training,
           "yaw_frame": LINE_OF_SIGHT}
    doc.update(head_meta)  # ordinal, and the CLM cutpoints
    return doc


def parse(custom: dict, source: str) -> dict:
    """The document from onnxruntime's custom metadata map; ModelError naming what is missing."""
    if KEY not in custom:
        raise ModelError(f"{source} has no '{KEY}' metadata: not a DOLO export (make one: duckiefollow dolo export)")
    try:
        doc = json.loads(custom[KEY])
    except json.JSONDecodeError as err:
        raise ModelError(f"{source}: its '{KEY}' metadata is not JSON ({err})") from err
    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise ModelError(f"{source}: its '{KEY}' metadata lacks {', '.join(missing)}")
    if doc["format"] != FORMAT:
        raise ModelError(f"{source}: metadata format {doc['format']!r}, this code reads {FORMAT!r}")
    if doc["ordinal"] == "clm" and not {"distance_cutpoints", "rotation_cutpoints"} <= set(doc):
        raise ModelError(f"{source}: a cumulative link model without its cutpoints in the metadata")
    return doc
