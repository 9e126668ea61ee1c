"""Debug drawing of a Detection over its frame: what was found and the lane it implies."""

from __future__ import annotations

import math

import cv2
import numpy as np

from services.lane.detector import Detection
from shared.camera import Camera

YELLOW, WHITE, RED = (0, 220, 255), (255, 255, 255), (0, 0, 255)
INNER, OUTER = (80, 220, 80), (220, 120, 40)
FIT = (255, 0, 255)


def _lane_curve(pose, offset: float, params: dict) -> np.ndarray:
    """Ground points (robot frame) of the fitted marking at ``offset``, up to 1 m along the lane and a quarter
    turn: the lane centre's curvature at the foot point, and past ``change_ahead_m`` the one beyond (the fit
    from the map's bends); a marking is the centre moved ``offset`` along its normal (concentric arcs)."""
    ds = 1.0 / 80
    s = np.arange(81) * ds
    change = pose.change_ahead_m if pose.change_ahead_m > 0 else np.inf
    kappa = np.where(s < change, pose.curvature, pose.curvature_ahead)
    theta = np.concatenate(([0.0], np.cumsum(kappa[:-1] * ds)))
    mid = theta + 0.5 * kappa * ds  # the heading half a step on: exact enough for an arc's chord
    centre = np.column_stack((np.concatenate(([0.0], np.cumsum(np.cos(mid[:-1]) * ds))),
                              np.concatenate(([0.0], np.cumsum(np.sin(mid[:-1]) * ds)))))
    lane = centre + offset * np.column_stack((-np.sin(theta), np.cos(theta)))
    lane = lane[np.abs(theta) <= math.pi / 2 + 1e-9]  # a Duckietown bend turns a quarter circle, no more
    # Lane frame -> robot frame: undo p = (0, e) + R(phi) q.
    e, phi = pose.lateral_m, pose.heading_rad
    c, sn = math.cos(phi), math.sin(phi)
    d = lane - np.array([0.0, e])
    q = np.column_stack((c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1]))
    return q[(q[:, 0] > 0.08) & (q[:, 0] < params["image"]["max_distance_m"])]


def draw(bgr: np.ndarray, det: Detection, camera: Camera, params: dict) -> np.ndarray:
    """A copy of the frame with the detections, the fitted lane and a status line."""
    img = bgr.copy()
    h, w = img.shape[:2]
    cv2.line(img, (0, det.crop_row), (w, det.crop_row), (90, 90, 90), 1)
    for (a, b), inner in zip(det.white_segments, det.white_inner):
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), INNER if inner else OUTER, 2, cv2.LINE_AA)
    for a, b in det.red_segments:
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), (0, 120, 255), 1, cv2.LINE_AA)
    for a, b in det.yellow_segments:
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), YELLOW, 2, cv2.LINE_AA)
    for c in det.dash_centres:
        cv2.circle(img, tuple(map(int, c)), 5, (0, 0, 0), -1)
        cv2.circle(img, tuple(map(int, c)), 3, YELLOW, -1)
    if det.white_average is not None:
        a, b = det.white_average
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), WHITE, 1, cv2.LINE_AA)
    if det.stop_line is not None:
        a, b = det.stop_line.image_line
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), RED, 4, cv2.LINE_AA)
    pose = det.pose
    if pose.valid:
        lane = params["lane"]
        for off in (lane["yellow_m"], 0.0, lane["white_inner_m"]):  # fitted markings and lane centre
            px = camera.to_image(_lane_curve(pose, off, params))
            if len(px) > 1:
                cv2.polylines(img, [np.round(px).astype(np.int32)], False, FIT, 1, cv2.LINE_AA)
    text = (f"{pose.status}  e={100 * pose.lateral_m:+.1f}cm  phi={math.degrees(pose.heading_rad):+.1f}deg"
            f"  conf={pose.confidence:.2f}")
    if det.stop_line is not None:
        text += f"  stop={det.stop_line.distance_m:.2f}m ({det.stop_line.length_px:.0f}px)"
    cv2.rectangle(img, (0, 0), (w, 22), (0, 0, 0), -1)
    cv2.putText(img, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img
