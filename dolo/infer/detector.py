"""DOLO inference with onnxruntime alone (no torch): preprocess, run, decode, NMS.

Input: an RGB uint8 image of any size (the sim's camera gives 640x480). It is letterboxed into the
model's input exactly as training did (``dolo.train.augment.letterbox``: aspect kept, INTER_AREA when
shrinking, grey 114 padding, centred), scaled to 0..1 and fed as (1, 3, H, W) float32.

The graph's one output is the decoded head (``dolo.model.yolo.Detect``): per anchor, box centre and
size in input pixels, objectness and class probabilities, then the raw ordinal and continuous heads.
Outside the graph, in numpy: score = objectness x class probability (YOLOv5's), a confidence
threshold, class-aware NMS (OpenCV's ``NMSBoxesBatched``), boxes mapped back to the source image's
pixels, and the heads decoded (``dolo.train.decode_np``): bin probabilities (softmax for CE; the
cumulative link model with the trained cutpoints from the metadata for CLM), distance in metres (exp
of the log-distance channel), the bearing of the box centre's ray on the ground plane through the
training camera (``shared.camera``, scaled to the image's size), and the relative yaw: atan2 of the
sin, cos channels, which are of the observation angle (yaw relative to the line of sight), plus the
bearing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from dolo.infer import metadata
from dolo.infer.metadata import ModelError
from dolo.infer.schema import Detection
from dolo.train import augment, decode_np
from shared.camera import Camera

CONF_THRESHOLD = 0.25  # YOLOv5's detect default: the operating point of detect and Table III's P/R
IOU_THRESHOLD = 0.45  # NMS overlap, YOLOv5's default
MAX_DETECTIONS = 100  # per image (COCO's maxDets)
EVAL_CONF_THRESHOLD = 0.001  # for mAP: the whole precision-recall curve, as YOLOv5's val does


@dataclass
class Timings:
    """Milliseconds per stage of the last call to ``Detector.detect``."""

    preprocess_ms: float = 0.0
    model_ms: float = 0.0
    postprocess_ms: float = 0.0

    @property
    def total_ms(self) -> float:
        return self.preprocess_ms + self.model_ms + self.postprocess_ms


@dataclass
class Detector:
    """An exported DOLO model in onnxruntime. ``threads``: intra-op threads (1 for the latency target)."""

    model_path: Path
    threads: int = 1
    conf_threshold: float = CONF_THRESHOLD
    iou_threshold: float = IOU_THRESHOLD
    max_detections: int = MAX_DETECTIONS
    # onnxruntime.SessionOptions to use instead of building them from ``threads``: a service
    # that shares the machine (services/tracker/threads.py) passes its own.
    session_options: Optional[object] = None
    meta: dict = field(init=False)
    last_timings: Timings = field(init=False, default_factory=Timings)

    def __post_init__(self) -> None:
        import onnxruntime as ort  # here, so that importing this module stays cheap

        self.model_path = Path(self.model_path)
        if not self.model_path.is_file():
            raise ModelError(f"model {self.model_path} does not exist (train and export one, or use models/dolo.onnx)")
        options = self.session_options
        if options is None:
            options = ort.SessionOptions()
            options.intra_op_num_threads = max(1, int(self.threads))
        options.inter_op_num_threads = 1
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self.session = ort.InferenceSession(str(self.model_path), options, providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime raises its own exception types for unreadable files
            raise ModelError(f"model {self.model_path} cannot be loaded by onnxruntime: {err}") from err
        custom = self.session.get_modelmeta().custom_metadata_map
        self.meta = metadata.parse(custom, source=str(self.model_path))
        self.input_name = self.session.get_inputs()[0].name
        self.input_hw = tuple(self.meta["input_hw"])
        self.names = list(self.meta["names"])
        self.layout = {k: slice(*v) for k, v in self.meta["layout"].items()}
        cam = self.meta["camera"]
        self.camera = Camera(int(cam["width"]), int(cam["height"]), np.asarray(cam["K"], np.float64).reshape(3, 3),
                             np.zeros(0), float(cam["height_m"]), float(cam["pitch_rad"]), float(cam["forward_m"]))

    # --- the three stages -----------------------------------------------------------

    def preprocess(self, image_rgb: np.ndarray) -> np.ndarray:
        """RGB uint8 (H, W, 3) -> (1, 3, h, w) float32 0..1, letterboxed as in training."""
        if image_rgb.ndim != 3 or image_rgb.shape[2] != 3:
            raise ValueError(f"expected an RGB image (H, W, 3), got shape {image_rgb.shape}")
        boxed, _ = augment.letterbox(image_rgb, np.zeros((0, len(augment.LABEL_COLUMNS))), self.input_hw)
        return (boxed.transpose(2, 0, 1)[None].astype(np.float32)) * np.float32(1.0 / 255.0)

    def run(self, tensor: np.ndarray) -> np.ndarray:
        """(1, 3, h, w) -> the graph's (N, no) decoded predictions."""
        return self.session.run(None, {self.input_name: tensor})[0][0]

    def postprocess(self, pred: np.ndarray, src_hw: tuple[int, int], conf_threshold: Optional[float] = None,
                    camera: Optional[Camera] = None) -> list[Detection]:
        """Detections in the source image's pixels. ``camera``: the one that took the image, for the
        bearings (default: the training camera in the metadata); either is scaled to the image's size."""
        conf = self.conf_threshold if conf_threshold is None else conf_threshold
        lay = self.layout
        obj = pred[:, lay["obj"]][:, 0]
        keep = obj > conf  # score <= objectness, so this drops nothing NMS would keep
        pred = pred[keep]
        if not len(pred):
            return []
        cls_probs = pred[:, lay["cls"]] * pred[:, lay["obj"]]
        class_ids = cls_probs.argmax(1)
        scores = cls_probs[np.arange(len(pred)), class_ids]
        ok = scores > conf
        pred, class_ids, scores = pred[ok], class_ids[ok], scores[ok]
        if not len(pred):
            return []
        xywh = pred[:, lay["box"]].astype(np.float64)
        corner = np.column_stack((xywh[:, 0] - xywh[:, 2] / 2, xywh[:, 1] - xywh[:, 3] / 2, xywh[:, 2], xywh[:, 3]))
        kept = cv2.dnn.NMSBoxesBatched(corner.tolist(), scores.astype(float).tolist(), class_ids.tolist(), conf,
                                       self.iou_threshold, top_k=self.max_detections)
        kept = np.asarray(kept, dtype=int).reshape(-1)
        if not len(kept):
            return []
        kept = kept[np.argsort(-scores[kept], kind="stable")][: self.max_detections]
        pred, class_ids, scores = pred[kept], class_ids[kept], scores[kept]
        xyxy = np.column_stack((corner[kept, 0], corner[kept, 1], corner[kept, 0] + corner[kept, 2],
                                corner[kept, 1] + corner[kept, 3]))
        h, w = src_hw
        boxes = augment.unletterbox_xyxy(xyxy, (h, w), self.input_hw)
        boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, w)
        boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, h)
        dist_p, rot_p = self._bin_probs(pred)
        distance = decode_np.distance_m(pred[:, lay["dist_m"]][:, 0])
        centres = np.column_stack(((boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2))
        bearing = (camera or self.camera).scaled_to(w, h).bearing(centres)
        yaw = decode_np.yaw_rad(pred[:, lay["yaw"]])
        if self.meta.get("yaw_frame") == metadata.LINE_OF_SIGHT:  # the head gives the observation angle
            yaw = np.arctan2(np.sin(yaw + bearing), np.cos(yaw + bearing))
        out = []
        for i in range(len(pred)):
            c = int(class_ids[i])
            out.append(Detection(
                class_name=self.names[c], class_id=c, score=float(scores[i]), box=[float(v) for v in boxes[i]],
                distance_m=float(distance[i]), bearing_rad=float(bearing[i]), yaw_rad=float(yaw[i]),
                distance_bin=int(dist_p[i].argmax()), rotation_bin=int(rot_p[i].argmax()),
                distance_probs=[float(p) for p in dist_p[i]], rotation_probs=[float(p) for p in rot_p[i]]))
        return out

    def _bin_probs(self, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dist_raw, rot_raw = pred[:, self.layout["dist"]], pred[:, self.layout["rot"]]
        if self.meta["ordinal"] == "clm":
            return (decode_np.clm_probs(dist_raw, self.meta["distance_cutpoints"]),
                    decode_np.clm_probs(rot_raw, self.meta["rotation_cutpoints"]))
        return decode_np.ce_probs(dist_raw), decode_np.ce_probs(rot_raw)

    # --- all of it ----------------------------------------------------------------

    def detect(self, image_rgb: np.ndarray, conf_threshold: Optional[float] = None,
               camera: Optional[Camera] = None) -> list[Detection]:
        """Detections in ``image_rgb`` (RGB uint8, any size), best first; stage times in ``last_timings``.
        ``camera``: the camera that took it (see ``postprocess``)."""
        t0 = time.perf_counter()
        tensor = self.preprocess(image_rgb)
        t1 = time.perf_counter()
        pred = self.run(tensor)
        t2 = time.perf_counter()
        dets = self.postprocess(pred, image_rgb.shape[:2], conf_threshold, camera)
        t3 = time.perf_counter()
        self.last_timings = Timings((t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3)
        return dets


def read_rgb(path: Path) -> np.ndarray:
    """An image file as RGB uint8; a clear error for a missing or unreadable one."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


