"""The DOLO loss: YOLOv5's box, objectness and class terms, two ordinal terms and two continuous ones.

L = w_box * (1 - CIoU) + w_obj * BCE(obj, IoU) + w_cls * BCE(cls) + w_dist * L_dist + w_rot * L_rot
    + w_dist_m * smoothL1(log distance) + w_yaw * smoothL1((sin, cos) of the observation angle)

Head outputs (the model's layout): a list with one tensor per scale (strides 8, 16, 32), each
``(B, 3, H, W, O)`` with channels ``[tx, ty, tw, th, obj, cls (nc), dist (d_out), rot (r_out),
dist_m (1), yaw_sin, yaw_cos]``; d_out = r_out = 5 for the CE heads and 1 (the latent f) for the
cumulative link heads. Decoding: xy = (sigmoid * 2 - 0.5 + grid) * stride, wh = (sigmoid * 2)^2 * anchor;
distance_m = exp(dist_m) (the channel is log metres); the yaw channels are the sin and cos of the
**observation angle** alpha = yaw - bearing, the object's heading relative to the line of sight to it,
which is what its appearance shows wherever it is in the image (KITTI's alpha); the relative yaw is
atan2(yaw_sin, yaw_cos) + the bearing of the box centre, added at decoding (``dolo.infer.detector``).

Targets: one tensor ``(M, 11)`` for the batch, ``TARGET_COLUMNS``:
``[image_index, class, cx, cy, w, h, distance_bin, rotation_bin, distance_m, yaw_sin, yaw_cos]``
(yaw_sin, yaw_cos: of the observation angle yaw - bearing)
with cx, cy, w, h **normalised to the model input** (after letterboxing; YOLOv5's convention, and
what the YOLO text files hold, mapped by ``dolo.train.augment.letterbox``). An unknown bin is -1 and
an unknown distance or yaw is NaN: that box still trains box, objectness and class, and the
unknown term is skipped for it.

Assignment (YOLOv5's): a box goes to every anchor whose shape ratio to it is within 4 on both
sides, in its centre cell and the two neighbouring cells nearest the centre, on each scale.
Objectness targets are the CIoU of the prediction (detached, floored at 0), objectness losses are
balanced 4.0 / 1.0 / 0.4 over P3 / P4 / P5. Each term is a mean (no multiplication by the batch
size as YOLOv5 does, and no rescaling of the objectness gain by image size or of the class gain by
the number of classes), so the weights are Table II's as they are.

The cumulative link heads' cutpoints are parameters of this module's ``dist_head``/``rot_head``:
give the optimiser ``loss.parameters()`` too (or pass heads the model owns).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from dolo.model.config import DEFAULT_ANCHORS, DoloConfig
from dolo.train.ordinal import NUM_BINS, make_head

TARGET_COLUMNS = ("image_index", "class", "cx", "cy", "w", "h", "distance_bin", "rotation_bin",
                  "distance_m", "yaw_sin", "yaw_cos")
# The model's defaults (dolo.model.config), one definition: strides and YOLOv5's anchors, P3 / P4 / P5.
STRIDES = DoloConfig.strides
ANCHORS = DEFAULT_ANCHORS
OBJ_BALANCE = (4.0, 1.0, 0.4)
ANCHOR_RATIO = 4.0


@dataclass
class LossWeights:
    """w1..w5 are Table II's (``for_head`` picks the CE or CLL row); the last two are ours.

    dist_m and yaw default to 0.05, the box term's weight: like the box they are regressions on a
    matched detection with per-box errors of order 0.1 (log-distance; sin/cos), so the same weight
    gives them a comparable pull, and they stay well under the objectness term, which decides
    whether anything is detected at all. The planner needs them (the bins are too coarse to steer by).

    Caution on the CLL row: both ordinal losses are negative log-likelihoods of the same size, so
    Table II's 0.001 gives the cumulative link heads 100 times less pull than CE's 0.1. The defaults
    reproduce the paper; a fair CE-vs-CLM comparison should also run CLM at 0.1 (``for_head("clm",
    dist=0.1, rot=0.1)``)."""
    box: float = 0.05
    obj: float = 0.16
    cls: float = 0.025
    dist: float = 0.1
    rot: float = 0.1
    dist_m: float = 0.05
    yaw: float = 0.05

    @classmethod
    def for_head(klass, kind: str, **overrides) -> "LossWeights":
        """Table II's defaults for ``"ce"`` (0.1 / 0.1) or ``"clm"``/``"cll"`` (0.001 / 0.001), then any
        field by name (``klass``, not ``cls``, so that the class weight ``cls`` can be overridden too)."""
        ordinal = {"ce": 0.1, "clm": 0.001, "cll": 0.001}[kind.lower()]
        return klass(**{"dist": ordinal, "rot": ordinal, **overrides})


def bbox_ciou(box1: torch.Tensor, box2: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Complete IoU of boxes (N, 4) as cx, cy, w, h, pairwise by row -> (N,).

    CIoU = IoU - d^2 / c^2 - alpha * v: d the centres' distance, c the enclosing box's diagonal,
    v the aspect ratios' disagreement (4 / pi^2 (atan(w2/h2) - atan(w1/h1))^2), alpha = v / (1 - IoU + v)."""
    (x1, y1, w1, h1), (x2, y2, w2, h2) = box1.unbind(-1), box2.unbind(-1)
    b1x0, b1x1, b1y0, b1y1 = x1 - w1 / 2, x1 + w1 / 2, y1 - h1 / 2, y1 + h1 / 2
    b2x0, b2x1, b2y0, b2y1 = x2 - w2 / 2, x2 + w2 / 2, y2 - h2 / 2, y2 + h2 / 2
    inter = ((torch.min(b1x1, b2x1) - torch.max(b1x0, b2x0)).clamp(0)
             * (torch.min(b1y1, b2y1) - torch.max(b1y0, b2y0)).clamp(0))
    union = w1 * h1 + w2 * h2 - inter + eps
    iou = inter / union
    cw = torch.max(b1x1, b2x1) - torch.min(b1x0, b2x0)
    ch = torch.max(b1y1, b2y1) - torch.min(b1y0, b2y0)
    c2 = cw ** 2 + ch ** 2 + eps
    d2 = (x2 - x1) ** 2 + (y2 - y1) ** 2
    v = (4 / math.pi ** 2) * (torch.atan(w2 / (h2 + eps)) - torch.atan(w1 / (h1 + eps))) ** 2
    with torch.no_grad():  # alpha is a weight, not something to push on (as in the CIoU paper)
        alpha = v / (v - iou + (1 + eps))
    return iou - (d2 / c2 + v * alpha)


class DoloLoss(nn.Module):
    def __init__(self, num_classes: int = 2, head: str = "ce", weights: Optional[LossWeights] = None,
                 anchors: Sequence = ANCHORS, strides: Sequence[int] = STRIDES,
                 balance: Sequence[float] = OBJ_BALANCE, dist_head: Optional[nn.Module] = None,
                 rot_head: Optional[nn.Module] = None):
        super().__init__()
        self.nc = num_classes
        self.weights = weights or LossWeights.for_head(head)
        self.dist_head = dist_head or make_head(head, NUM_BINS)
        self.rot_head = rot_head or make_head(head, NUM_BINS)
        self.strides = tuple(strides)
        self.balance = tuple(balance)
        self.register_buffer("anchors", torch.tensor(anchors, dtype=torch.float32))  # (nl, na, 2) pixels
        self.na = self.anchors.shape[1]
        d, r = self.dist_head.in_channels, self.rot_head.in_channels
        # Channel slices in the head's last dimension.
        self.c_cls = slice(5, 5 + num_classes)
        self.c_dist = slice(self.c_cls.stop, self.c_cls.stop + d)
        self.c_rot = slice(self.c_dist.stop, self.c_dist.stop + r)
        self.c_dist_m = self.c_rot.stop
        self.c_yaw = slice(self.c_dist_m + 1, self.c_dist_m + 3)
        self.num_outputs = self.c_yaw.stop

    @classmethod
    def for_model_config(cls, cfg, weights: Optional[LossWeights] = None) -> "DoloLoss":
        """The loss matching a model's config (anything with nc, ordinal, anchors, strides: DoloConfig)."""
        return cls(num_classes=cfg.nc, head=cfg.ordinal, weights=weights or LossWeights.for_head(cfg.ordinal),
                   anchors=cfg.anchors, strides=cfg.strides)

    def ordinal_probs(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Distance and rotation bin probabilities, each (..., 5), from head outputs (..., O), raw or decoded
        (the model's decoding leaves these channels raw)."""
        return self.dist_head.probs(out[..., self.c_dist]), self.rot_head.probs(out[..., self.c_rot])

    def export_meta(self) -> dict:
        """What decoding needs beyond the graph: the ordinal head kind and, for CLM, the trained cutpoints."""
        meta = {"ordinal": self.dist_head.kind}
        if self.dist_head.kind == "clm":
            meta["distance_cutpoints"] = [float(v) for v in self.dist_head.cutpoints().detach()]
            meta["rotation_cutpoints"] = [float(v) for v in self.rot_head.cutpoints().detach()]
        return meta

    def build_targets(self, preds: Sequence[torch.Tensor], targets: torch.Tensor):
        """Per scale: (image, anchor, gy, gx) indices, box (offset in cell, wh in cells), the matched
        target rows and anchor sizes in cells. YOLOv5's assignment (see the module docstring)."""
        nt = targets.shape[0]
        device = targets.device
        ai = torch.arange(self.na, device=device, dtype=targets.dtype).view(self.na, 1).repeat(1, nt)
        # (na, nt, 12): each target once per anchor, the anchor index appended.
        t_all = torch.cat((targets.repeat(self.na, 1, 1), ai[..., None]), 2)
        # The two neighbours: left/up/right/down, half a cell each way.
        off = torch.tensor([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]], device=device, dtype=targets.dtype) * 0.5
        out = []
        for i, p in enumerate(preds):
            _, _, ny, nx, _ = p.shape
            anchors = self.anchors[i] / self.strides[i]  # cells
            gain = torch.ones(t_all.shape[-1], device=device, dtype=targets.dtype)
            gain[2:6] = torch.tensor([nx, ny, nx, ny], device=device, dtype=targets.dtype)
            t = t_all * gain  # boxes in cells of this scale
            if nt:
                ratio = t[..., 4:6] / anchors[:, None]
                keep = torch.max(ratio, 1 / ratio).max(2)[0] < ANCHOR_RATIO
                t = t[keep]
                gxy = t[:, 2:4]
                gxi = gain[[2, 3]] - gxy
                # A neighbour is used when the centre lies in that half of its cell (and not on the border).
                j, k = ((gxy % 1 < 0.5) & (gxy > 1)).T
                lft, m = ((gxi % 1 < 0.5) & (gxi > 1)).T
                mask = torch.stack((torch.ones_like(j), j, k, lft, m))
                t = t.repeat((5, 1, 1))[mask]
                offsets = (torch.zeros_like(gxy)[None] + off[:, None])[mask]
            else:
                t = t_all[0]
                offsets = 0
            gxy = t[:, 2:4]
            gij = (gxy - offsets).long()
            gi, gj = gij[:, 0].clamp_(0, nx - 1), gij[:, 1].clamp_(0, ny - 1)
            b, a = t[:, 0].long(), t[:, -1].long()
            tbox = torch.cat((gxy - torch.stack((gi, gj), 1), t[:, 4:6]), 1)
            out.append(((b, a, gj, gi), tbox, t, anchors[a]))
        return out

    def forward(self, preds: Sequence[torch.Tensor], targets: torch.Tensor):
        """-> (total loss, {term: float}). ``preds`` as the module docstring says; targets (M, 11)."""
        device = preds[0].device
        zero = torch.zeros((), device=device)
        terms = {k: zero for k in ("box", "obj", "cls", "dist", "rot", "dist_m", "yaw")}
        targets = targets.to(device=device, dtype=preds[0].dtype)
        for i, (p, ((b, a, gj, gi), tbox, t, anch)) in enumerate(zip(preds, self.build_targets(preds, targets))):
            tobj = torch.zeros(p.shape[:4], device=device, dtype=p.dtype)
            n = b.shape[0]
            if n:
                ps = p[b, a, gj, gi]  # (n, O) the matched predictions
                pxy = ps[:, :2].sigmoid() * 2 - 0.5
                pwh = (ps[:, 2:4].sigmoid() * 2) ** 2 * anch
                iou = bbox_ciou(torch.cat((pxy, pwh), 1), tbox)
                terms["box"] = terms["box"] + (1.0 - iou).mean()
                tobj[b, a, gj, gi] = iou.detach().clamp(0).to(tobj.dtype)
                if self.nc > 1:  # one class needs no class loss (YOLOv5's rule)
                    tcls = F.one_hot(t[:, 1].long(), self.nc).to(ps.dtype)
                    terms["cls"] = terms["cls"] + F.binary_cross_entropy_with_logits(ps[:, self.c_cls], tcls)
                terms["dist"] = terms["dist"] + self._ordinal(self.dist_head, ps[:, self.c_dist], t[:, 6])
                terms["rot"] = terms["rot"] + self._ordinal(self.rot_head, ps[:, self.c_rot], t[:, 7])
                dist_m = t[:, 8]
                ok = torch.isfinite(dist_m) & (dist_m > 0)
                if ok.any():
                    terms["dist_m"] = terms["dist_m"] + F.smooth_l1_loss(
                        ps[ok, self.c_dist_m], torch.log(dist_m[ok]), beta=0.1)
                yaw = t[:, 9:11]
                ok = torch.isfinite(yaw).all(1)
                if ok.any():
                    terms["yaw"] = terms["yaw"] + F.smooth_l1_loss(ps[ok][:, self.c_yaw], yaw[ok], beta=0.1)
            terms["obj"] = terms["obj"] + F.binary_cross_entropy_with_logits(p[..., 4], tobj) * self.balance[i]
        w = self.weights
        total = (w.box * terms["box"] + w.obj * terms["obj"] + w.cls * terms["cls"] + w.dist * terms["dist"]
                 + w.rot * terms["rot"] + w.dist_m * terms["dist_m"] + w.yaw * terms["yaw"])
        return total, {k: float(v.detach()) for k, v in terms.items()}

    @staticmethod
    def _ordinal(head: nn.Module, raw: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
        """Mean -log P(bin) over the boxes whose bin is known (-1 is skipped)."""
        known = bins >= 0
        if not known.any():
            return raw.sum() * 0.0  # keeps the graph connected, adds nothing
        return head.nll(raw[known], bins[known].long()).mean()


def labels_to_targets(labels_per_image: Sequence) -> torch.Tensor:
    """Label rows (``dolo.train.augment.LABEL_COLUMNS``, normalised to the model input) of each image
    in a batch -> the (M, 11) targets tensor, with the image's index first and the observation angle
    (yaw - bearing) as (sin, cos)."""
    rows = []
    for index, labels in enumerate(labels_per_image):
        lab = torch.as_tensor(labels, dtype=torch.float32).reshape(-1, 10)
        if not lab.shape[0]:
            continue
        alpha = lab[:, 9] - lab[:, 8]  # observation angle: yaw - bearing (NaN if either is unknown)
        rows.append(torch.cat((torch.full((lab.shape[0], 1), float(index)), lab[:, :8],
                               torch.sin(alpha)[:, None], torch.cos(alpha)[:, None]), 1))
    return torch.cat(rows) if rows else torch.zeros((0, len(TARGET_COLUMNS)))
