"""The lane detector: yellow dashes, white edges and red stop lines in a BGR frame.

The paper's method, with ground projection on top:
- yellow: each dash is a blob; its centre P_i. Consecutive centres (nearest
  first) form segments; a segment longer than ``yellow.max_join_m`` on the
  ground is dropped (it joins a dash to a duckie, not two dashes).
- white: colour mask, erosion and dilation, Hough on the mask's edges; the
  average line is kept for the paper's steering cue, and each edge is told
  inner (white beyond it) or outer, since they lie 4 cm apart on the ground.
- red: colour mask, erosion and dilation, Hough on the strips' near edges,
  near-horizontal lines only, the closest one that crosses our lane; its pixel
  length is the paper's "intersection is near" cue.
Then ``pose.fit_lane`` turns the ground points into a lateral offset and heading.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from services.lane import pose as lane_pose
from services.lane.memory import MarkingMemory, Markings, MemoryParams
from shared.camera import Camera
from shared.ego_motion import CameraMotion

DEFAULTS = Path(__file__).with_name("defaults.yaml")


@dataclass
class StopLine:
    distance_m: float  # camera's ground point to the line's near edge, perpendicular
    length_px: float  # in the input image's pixels (the paper's 300 px at 640 wide)
    image_line: np.ndarray  # (2, 2) endpoints, input-image pixels


@dataclass
class Detection:
    """What one frame showed. Image coordinates are the input image's pixels."""

    pose: lane_pose.LanePose
    dash_centres: np.ndarray  # (N, 2) P_i, image px
    yellow_segments: np.ndarray  # (M, 2, 2) kept P_i -> P_i+1 segments, image px
    white_segments: np.ndarray  # (K, 2, 2) Hough edge segments, image px
    white_inner: np.ndarray  # (K,) bool: the edge has white beyond it (faces the lane)
    white_average: Optional[np.ndarray]  # (2, 2) the paper's average white line, image px
    red_segments: np.ndarray  # (R, 2, 2) near-horizontal red edges, image px
    stop_line: Optional[StopLine]
    road_fraction: float
    processing_ms: float = 0.0
    crop_row: int = 0  # first processed row, in input pixels
    extra: dict = field(default_factory=dict)


def _mask(hsv: np.ndarray, rng: dict) -> np.ndarray:
    m = cv2.inRange(hsv, np.array(rng["lower"], np.uint8), np.array(rng["upper"], np.uint8))
    if "lower2" in rng:
        m |= cv2.inRange(hsv, np.array(rng["lower2"], np.uint8), np.array(rng["upper2"], np.uint8))
    return m


def _clean(mask: np.ndarray, kernel: np.ndarray, p: dict) -> np.ndarray:
    mask = cv2.erode(mask, kernel, iterations=p["erode_iterations"])
    return cv2.dilate(mask, kernel, iterations=p["dilate_iterations"])


def _hough(edges: np.ndarray, h: dict) -> np.ndarray:
    lines = cv2.HoughLinesP(edges, h["rho"], math.radians(h["theta_deg"]), h["threshold"],
                            minLineLength=h["min_line_length"], maxLineGap=h["max_line_gap"])
    return np.zeros((0, 4), np.float64) if lines is None else lines.reshape(-1, 4).astype(np.float64)


class LaneDetector:
    """Holds the parameters (``defaults.yaml``'s shape) and the camera model; ``detect`` runs one frame."""

    def __init__(self, params: dict):
        self.p = params
        k = self.p["morphology"]["kernel_px"]
        self.kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
        self._camera_key = None
        self.memory = MarkingMemory(MemoryParams.from_dict(self.p.get("memory", {})))

    def geometry(self, camera: Camera, width: int, height: int) -> tuple[Camera, float, int]:
        """For a ``width`` x ``height`` frame from ``camera``: the processing camera
        (shrunk to ``image.process_width``), the shrink factor and the crop row, cached."""
        key = (id(camera), width, height)
        if key != self._camera_key:
            camera = camera.scaled_to(width, height)  # a resized stream
            s = self.p["image"]["process_width"] / width
            small = camera.scaled(s, s)
            far_row = small.row_at_distance(self.p["image"]["max_distance_m"])
            crop = int(np.clip(math.floor(far_row), 0, small.height - 8))
            self._camera_key, self._small, self._scale, self._crop = key, small, s, crop
        return self._small, self._scale, self._crop

    def detect(self, bgr: np.ndarray, camera: Camera, motion: Optional[CameraMotion] = None) -> Detection:
        """One frame. ``motion``: the axle's motion since the last frame (shared/ego_motion.py), which
        moves the remembered markings (memory.py); None forgets them, and the fit has this frame alone."""
        t0 = time.perf_counter()
        p = self.p
        h, w = bgr.shape[:2]
        cam, s, crop = self.geometry(camera, w, h)
        small = cv2.resize(bgr, (cam.width, cam.height), interpolation=cv2.INTER_AREA) if s != 1 else bgr
        hsv = cv2.cvtColor(small[crop:], cv2.COLOR_BGR2HSV)
        offset = np.array([0.0, crop])  # crop pixels -> processing pixels

        mp = p["morphology"]
        yellow = _clean(_mask(hsv, p["colors"]["yellow"]), self.kernel, mp)
        white = _clean(_mask(hsv, p["colors"]["white"]), self.kernel, mp)
        red = _clean(_mask(hsv, p["colors"]["red"]), self.kernel, mp)
        road = _mask(hsv[-hsv.shape[0] // 2::4, ::4], p["colors"]["road"])
        road_fraction = float(np.count_nonzero(road)) / max(road.size, 1)

        centres, yseg, ypts, yground = self._yellow(yellow, cam, offset)
        wseg, winner, wpts, woff, wavg, wground = self._white(white, cam, offset)
        yoff = p["lane"]["yellow_m"]
        points = np.concatenate((ypts, wpts))
        offsets = np.concatenate((np.full(len(ypts), yoff), woff))
        kinds = np.concatenate((np.zeros(len(ypts), np.int8), np.ones(len(wpts), np.int8)))
        seg_a = np.concatenate((yground[:, 0], wground[:, 0]))
        seg_b = np.concatenate((yground[:, 1], wground[:, 1]))
        seg_off = np.concatenate((np.full(len(yground), yoff), woff[:len(wground)]))
        seen = Markings(points, offsets, kinds, seg_a, seg_b, seg_off)
        fitted = self._fit(seen, self._recall(motion, cam, crop), road_fraction)
        self._remember(seen, fitted)
        rseg, stop = self._red(red, cam, offset, fitted, s)

        back = 1.0 / s  # processing pixels -> input pixels
        det = Detection(
            pose=fitted, dash_centres=centres * back, yellow_segments=yseg * back, white_segments=wseg * back,
            white_inner=winner, white_average=None if wavg is None else wavg * back, red_segments=rseg * back,
            stop_line=stop, road_fraction=road_fraction, crop_row=int(crop * back),
        )
        det.processing_ms = (time.perf_counter() - t0) * 1000.0
        return det

    def _fit(self, seen: Markings, recalled: Markings, road_fraction: float) -> lane_pose.LanePose:
        """The lane fit over this frame's markings and the recalled ones (behind the robot too). The
        remembered road must not overrule the yellow dashes seen now: on a sharp right bend the fit could
        keep the straight behind us and leave the arc ahead out, and a confident wrong heading turned the
        follower round (ETH_small_intersect seed 2). Such a frame is fitted alone."""
        fp, mp = self.p["fit"], self.memory.params

        def fit(m: Markings, weights=None, retry: bool = False) -> lane_pose.LanePose:
            fitted = lane_pose.fit_lane(m.points, m.offsets, m.kinds, m.seg_a, m.seg_b, m.seg_off, road_fraction,
                                        fp, self.p["lane"], min_x=-mp.behind_m if len(m) > len(seen) else 0.0,
                                        weights=weights, retry=retry)
            fitted.inliers = fitted.inliers[:len(seen)]  # the overlay draws this frame's points
            fitted.remembered_points = len(m) - len(seen)
            return fitted

        if len(recalled):
            near = (seen.points[:, 0] > 0) & (seen.points[:, 0] <= fp["max_point_distance_m"])
            yellow = near & (seen.kinds == lane_pose.YELLOW)

            def explains_yellow(fitted: lane_pose.LanePose) -> bool:
                return yellow.sum() < mp.min_yellow or fitted.inliers[yellow].mean() >= mp.min_yellow_explained

            joined = seen.joined(recalled)
            weights = np.concatenate((np.ones(len(seen)), np.full(len(recalled), mp.weight)))
            fitted = fit(joined, weights)
            if fitted.valid and explains_yellow(fitted):
                return fitted
            if fp["retry_starts"]["enabled"]:
                # The straight starts found no road that explains the dashes seen now with the road behind
                # us: in the closed loop, at the entry of a sharp bend (the bend begins ahead of the foot
                # point, which the one change of curvature at the robot cannot say). From the map's bends:
                retried = fit(joined, weights, retry=True)
                if retried.valid and explains_yellow(retried):
                    return retried
            if not fitted.valid:
                return fitted
            # Kept, not forgotten: cleared, it could not come back on the rest of a bend, where a frame
            # alone often gives no estimate to remember (closed loop: curve frames with one 83 -> 49 %).
        return fit(seen)

    def _remember(self, seen: Markings, fitted: lane_pose.LanePose) -> None:
        """This frame's points its fit explains, not a cross street's lines; nothing from a frame with no
        estimate. Remembering every point measured worse on curve and intersection tiles (docs/lane.md)."""
        if self.memory.params.enabled and fitted.valid:
            self.memory.add(seen.subset(fitted.inliers))

    def _recall(self, motion: Optional[CameraMotion], cam: Camera, crop: int) -> Markings:
        """The remembered markings out of this frame's view, moved by ``motion``."""
        if not self.memory.params.enabled:
            return Markings.empty()
        self.memory.move(motion)

        def in_view(ground: np.ndarray) -> np.ndarray:
            px = cam.to_image(ground)
            ahead = ground[:, 0] > cam.forward_m
            return ahead & (px[:, 0] >= 0) & (px[:, 0] < cam.width) & (px[:, 1] >= crop) & (px[:, 1] < cam.height)

        return self.memory.recall(in_view)

    # --- yellow: dash centres P_i -----------------------------------------------

    def _yellow(self, mask, cam: Camera, offset):
        yp = self.p["yellow"]
        n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        area = stats[1:, cv2.CC_STAT_AREA]
        keep = (area >= yp["min_area_px"]) & (area <= yp["max_area_px"])
        centres = centroids[1:][keep] + offset  # (N, 2) processing px
        empty = np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2))
        if len(centres) == 0:
            return empty
        st = stats[1:][keep]
        # Top and bottom of each blob, on the ground: a dash is flat and short; a
        # duckie stands up, so its top projects far beyond its foot.
        cx = centres[:, 0]
        top = np.column_stack((cx, st[:, cv2.CC_STAT_TOP] + offset[1]))
        bottom = np.column_stack((cx, st[:, cv2.CC_STAT_TOP] + st[:, cv2.CC_STAT_HEIGHT] + offset[1]))
        gt, okt = cam.to_ground(top)
        gbm, _ = cam.to_ground(bottom)
        ground, ok = cam.to_ground(centres)
        ok &= okt & (gt[:, 0] - gbm[:, 0] <= yp["max_extent_m"])
        centres, ground = centres[ok], ground[ok]
        if len(centres) == 0:
            return empty
        order = np.argsort(ground[:, 0])  # nearest first: "consecutive" along the road
        centres, ground = centres[order], ground[order]
        gaps = np.linalg.norm(np.diff(ground, axis=0), axis=1)
        joined = gaps <= yp["max_join_m"]
        segments = (np.stack((centres[:-1][joined], centres[1:][joined]), axis=1) if len(centres) > 1
                    else np.zeros((0, 2, 2)))
        # A dash joined to nothing may be a duckie; keep lone dashes only when they are all we have.
        in_segment = np.zeros(len(centres), bool)
        if len(centres) > 1:
            in_segment[:-1] |= joined
            in_segment[1:] |= joined
        use = in_segment if in_segment.any() else np.ones(len(centres), bool)
        gsegs = np.stack((ground[:-1][joined], ground[1:][joined]), axis=1) if len(centres) > 1 else np.zeros((0, 2, 2))
        return centres, segments.reshape(-1, 2, 2), ground[use], gsegs.reshape(-1, 2, 2)

    # --- white: Hough on the mask's edges, inner or outer -------------------------

    def _white(self, mask, cam: Camera, offset):
        wp, lane = self.p["white"], self.p["lane"]
        edges = cv2.Canny(mask, 50, 150)
        lines = _hough(edges, wp["hough"])  # (K, 4) crop px
        empty = (np.zeros((0, 2, 2)), np.zeros(0, bool), np.zeros((0, 2)), np.zeros(0), None, np.zeros((0, 2, 2)))
        if len(lines) == 0:
            return empty
        a, b = lines[:, :2], lines[:, 2:]
        # Point every segment up the image (away from the robot), so image-left is ground-left.
        flip = b[:, 1] > a[:, 1]
        a[flip], b[flip] = b[flip].copy(), a[flip].copy()
        d = b - a
        length = np.linalg.norm(d, axis=1) + 1e-9
        left = np.column_stack((d[:, 1], -d[:, 0])) / length[:, None]
        mid = (a + b) / 2
        hgt, wid = mask.shape

        def probe(pts):
            x = np.clip(np.rint(pts[:, 0]).astype(int), 0, wid - 1)
            y = np.clip(np.rint(pts[:, 1]).astype(int), 0, hgt - 1)
            return mask[y, x] > 0

        on_left = probe(mid + wp["side_probe_px"] * left)
        on_right = probe(mid - wp["side_probe_px"] * left)
        inner = on_right & ~on_left  # white beyond the edge, lane on our side of it
        outer = on_left & ~on_right
        decided = inner | outer
        a, b, mid, inner = a[decided] + offset, b[decided] + offset, mid[decided] + offset, inner[decided]
        if len(a) == 0:
            return empty
        ga, oka = cam.to_ground(a)
        gb, okb = cam.to_ground(b)
        gm, okm = cam.to_ground(mid)
        gd = gb - ga
        angle = np.degrees(np.arctan2(gd[:, 1], gd[:, 0]))
        ok = oka & okb & okm & (np.abs(angle) <= wp["max_angle_deg"])
        a, b, inner, ga, gb, gm = a[ok], b[ok], inner[ok], ga[ok], gb[ok], gm[ok]
        segs = np.stack((a, b), axis=1)
        pts = np.concatenate((ga, gm, gb))
        offs = np.where(inner, lane["white_inner_m"], lane["white_outer_m"])
        offs = np.concatenate((offs, offs, offs))
        average = None
        if len(segs):
            # The paper's steering cue: the length-weighted average of the white lines.
            wts = np.linalg.norm(b - a, axis=1)
            average = np.stack((np.average(a, axis=0, weights=wts), np.average(b, axis=0, weights=wts)))
        return segs, inner, pts, offs, average, np.stack((ga, gb), axis=1)

    # --- red: the closest near-horizontal stop line crossing our lane --------------

    def _red(self, mask, cam: Camera, offset, fitted: lane_pose.LanePose, scale: float):
        rp, lane = self.p["red"], self.p["lane"]
        near_edge = np.zeros_like(mask)
        near_edge[:-1] = mask[:-1] & ~mask[1:]  # red pixel with road below it: the strip's near side
        lines = _hough(near_edge, rp["hough"])
        if len(lines) == 0:
            return np.zeros((0, 2, 2)), None
        a, b = lines[:, :2] + offset, lines[:, 2:] + offset
        d = b - a
        tilt = np.degrees(np.arctan2(np.abs(d[:, 1]), np.abs(d[:, 0])))
        a, b = a[tilt <= rp["max_angle_deg"]], b[tilt <= rp["max_angle_deg"]]
        segs = np.stack((a, b), axis=1) if len(a) else np.zeros((0, 2, 2))
        if len(a) == 0:
            return segs, None
        ga, oka = cam.to_ground(a)
        gb, okb = cam.to_ground(b)
        ok = oka & okb
        cam_pt = np.array([cam.forward_m, 0.0])
        dist = _line_distance(cam_pt, ga, gb)
        # Lateral extent of each red edge in our lane's frame: it must cross our lane.
        e, phi = (fitted.lateral_m, fitted.heading_rad) if fitted.valid else (0.0, 0.0)
        ya, yb = _lane_y(ga, e, phi), _lane_y(gb, e, phi)
        lo, hi = np.minimum(ya, yb), np.maximum(ya, yb)
        cand = ok & (dist <= rp["max_distance_m"])
        # Hough cuts a slightly slanted edge into short pieces: judge each nearest
        # group of pieces together, and keep the first one that crosses our lane.
        for i in np.argsort(np.where(cand, dist, np.inf)):
            if not cand[i]:
                break
            same = cand & (np.abs(dist - dist[i]) <= rp["merge_m"])
            overlap = min(hi[same].max(), lane["yellow_m"]) - max(lo[same].min(), lane["white_inner_m"])
            if overlap < rp["min_lane_overlap_m"]:
                continue
            ends = np.concatenate((a[same], b[same]))
            near_line = np.stack((ends[np.argmin(ends[:, 0])], ends[np.argmax(ends[:, 0])]))
            d = float(np.median(dist[same]))
            if not self._flat_strip(mask, near_line - offset, d, cam):
                continue  # the lower edge of something red that stands up (a duckiebot, a cone)
            return segs, StopLine(d, float(near_line[1, 0] - near_line[0, 0]) / scale, near_line / scale)
        return segs, None

    def _flat_strip(self, mask: np.ndarray, line: np.ndarray, distance_m: float, cam: Camera) -> bool:
        """A stop line is paint on the floor: in every column along its near edge, the red
        above the edge is as deep as a strip ``strip_m`` wide lying there, and the same depth
        from column to column. The lower edge of something red that stands on the road (a
        duckiebot, a cone) has red of uneven depth, with gaps. ``line``: the near edge's ends,
        mask pixels."""
        rp = self.p["red"]
        expected = cam.row_at_distance(distance_m) - cam.row_at_distance(distance_m + rp["strip_m"])
        depths = []
        columns = np.linspace(line[0, 0], line[1, 0], rp["depth_columns"] + 2)[1:-1]
        for x in columns:
            col = int(round(x))
            f = (x - line[0, 0]) / max(line[1, 0] - line[0, 0], 1e-9)
            row = int(round(line[0, 1] + f * (line[1, 1] - line[0, 1])))
            if not 0 <= col < mask.shape[1]:
                continue
            red = mask[:, col] > 0
            low = [r for r in range(min(row + 4, len(red) - 1), max(row - 5, -1), -1) if red[r]]
            if not low:
                continue  # no red at the edge in this column: a gap
            top = low[0]
            while top > 0 and red[top - 1]:
                top -= 1
            depths.append(low[0] - top + 1)
        if len(depths) < rp["min_depth_share"] * len(columns):
            return False
        depths = np.sort(np.array(depths, dtype=float))
        median, slack = float(np.median(depths)), rp["depth_slack_px"]
        if not rp["min_depth_ratio"] * expected - slack <= median <= rp["max_depth_ratio"] * expected + slack:
            return False
        inner = depths[1:-1] if len(depths) > 3 else depths  # one odd column (a leader's wheel) is forgiven
        return float(inner[-1] - inner[0]) <= rp["max_depth_spread"] * median + slack


def _line_distance(p, a, b) -> np.ndarray:
    """Distance from point p to each infinite line through a[i], b[i]."""
    d = b - a
    n = np.linalg.norm(d, axis=1) + 1e-12
    return np.abs(d[:, 0] * (a[:, 1] - p[1]) - d[:, 1] * (a[:, 0] - p[0])) / n


def _lane_y(q, e, phi) -> np.ndarray:
    """Lateral coordinate in the lane frame of robot-frame points q (straight-lane approximation)."""
    return e + math.sin(phi) * q[:, 0] + math.cos(phi) * q[:, 1]
