"""mAP@0.5 and mAP@0.5:0.95 by pycocotools' COCOeval (the standard implementation, not ours).

Detections for mAP are taken at a near-zero threshold (0.001, as YOLOv5's val does) so that the whole
precision-recall curve counts; the true boxes are every labelled box, each image's size its own.
"""

from __future__ import annotations

import contextlib
import io
from typing import Optional, Sequence

import numpy as np

from dolo.evaluate.groundtruth import ImageTruth


def _coco_truth(truths: Sequence[ImageTruth], names: Sequence[str]):
    from pycocotools.coco import COCO

    images, annotations = [], []
    for t in truths:
        images.append({"id": t.image_id, "width": t.width, "height": t.height, "file_name": str(t.path)})
        for box, c in zip(t.boxes, t.classes):
            x0, y0, x1, y1 = (float(v) for v in box)
            annotations.append({"id": len(annotations) + 1, "image_id": t.image_id, "category_id": int(c) + 1,
                                "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0), "iscrowd": 0})
    coco = COCO()
    coco.dataset = {"images": images, "annotations": annotations,
                    "categories": [{"id": i + 1, "name": n} for i, n in enumerate(names)]}
    with contextlib.redirect_stdout(io.StringIO()):
        coco.createIndex()
    return coco


def coco_map(truths: Sequence[ImageTruth], detections: dict[int, list], names: Sequence[str],
             image_ids: Optional[Sequence[int]] = None) -> dict:
    """{map50, map50_95, per_class: {name: {ap50, ap50_95}}, pr_curves: {name: (recall, precision) at 0.5}}.

    ``detections``: image id -> Detection list (low threshold). ``image_ids`` limits it to a subset."""
    from pycocotools.cocoeval import COCOeval

    truth = _coco_truth(truths, names)
    ids = [t.image_id for t in truths] if image_ids is None else list(image_ids)
    results = [{"image_id": i, "category_id": d.class_id + 1, "score": float(d.score),
                "bbox": [d.box[0], d.box[1], d.box[2] - d.box[0], d.box[3] - d.box[1]]}
               for i in ids for d in detections.get(i, [])]
    empty = {"map50": 0.0, "map50_95": 0.0, "per_class": {n: {"map50": 0.0, "map50_95": 0.0} for n in names},
             "pr_curves": {}}
    if not results:
        return empty
    with contextlib.redirect_stdout(io.StringIO()):
        dets = truth.loadRes(results)
        ev = COCOeval(truth, dets, "bbox")
        ev.params.imgIds = ids
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    # precision: (T iou thresholds, R recall points, K classes, A areas, M maxDets); -1 where undefined.
    precision = ev.eval["precision"][:, :, :, 0, -1]
    recall_points = np.asarray(ev.params.recThrs)
    per_class, curves = {}, {}
    for k, name in enumerate(names):
        p = precision[:, :, k]
        ap_per_t = [float(row[row > -1].mean()) if (row > -1).any() else float("nan") for row in p]
        per_class[name] = {"map50": round(ap_per_t[0], 4), "map50_95": round(float(np.nanmean(ap_per_t)), 4)}
        if (p[0] > -1).any():
            curves[name] = (recall_points.tolist(), np.where(p[0] > -1, p[0], 0.0).tolist())
    return {"map50": round(float(ev.stats[1]), 4), "map50_95": round(float(ev.stats[0]), 4),
            "per_class": per_class, "pr_curves": curves}
