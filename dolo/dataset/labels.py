"""Ground-truth labels of one rendered frame, from the sim's state and an ID render.

Per object: the tight box of its visible pixels (the depth-tested ID pass), the
fraction of its silhouette that is visible (visible pixels over the pixels it would
cover drawn alone and, when it runs past the border, unclipped), whether it is cut
by the border, and its geometry relative to the camera: ground-plane distance to
its centre, bearing (+ left), relative yaw (+ turned left, 0 with its back to the
camera), and for duckiebots the distance to the centre of its rear face, the
quantity ``Target.distance_m`` means. Bins come from shared.bins on the centre
distance and the yaw.
"""

from __future__ import annotations

import math

import numpy as np

from services.sim import simulator as simmod
from services.sim.camera import CameraModel
from shared import bins
from shared.contract import LEADER_BODY
from shared.geometry import wrap_angle

ZOOM = 2.0  # the unclipped pass sees twice the image's extent each way: one of its pixels is four
EXTENDS_SLACK = (1.05, 8)  # zoomed area above normal * 1.05 + 8 px: the silhouette runs past the border
NEGATIVE_MIN_PX = 100
STOP_LINE_MAX_M = 1.2
REAR_HEIGHT_M = LEADER_BODY.marker_height_m  # the rear marker's centre height on the leader
DIGITS = 5


def negative_name(kind: str) -> str:
    if kind.startswith("sign"):
        return "sign"
    if kind in ("house", "building"):
        return "building"
    if kind in ("bus", "truck"):
        return "vehicle"
    if kind == "trafficlight":
        return "traffic_light"
    return kind


def camera_model(sim) -> CameraModel:
    return CameraModel(int(sim.camera_width), int(sim.camera_height), float(sim.cam_fov_y), float(sim.cam_height),
                       float(sim.cam_angle[0]), simmod.CAMERA_FORWARD_M)


def render_pos(sim) -> np.ndarray:
    """The follower position the camera renders from: domain randomisation shakes the camera."""
    pos = np.asarray(sim.cur_pos, dtype=float)
    if sim.domain_rand:
        pos = pos + np.asarray(sim.randomization_settings["camera_noise"], dtype=float)
    return pos


def camera_info(cam: CameraModel) -> dict:
    return {"K": [round(float(k), DIGITS) for k in cam.K.ravel()], "height_m": round(cam.height_m, DIGITS),
            "pitch_rad": round(math.radians(cam.pitch_deg), DIGITS), "forward_m": round(cam.forward_m, DIGITS)}


def _local_to_world(obj, x: float, y: float, z: float) -> np.ndarray:
    """A point of the object's frame (mesh units times scale) in simulator coordinates."""
    c, s = math.cos(obj.angle), math.sin(obj.angle)
    return np.array([obj.pos[0] + c * x + s * z, y, obj.pos[2] - s * x + c * z])


def object_centre3(obj) -> np.ndarray:
    """Centre of the object's mesh box in simulator coordinates."""
    lo, hi = obj.min_coords * obj.scale, obj.max_coords * obj.scale
    mid = (lo + hi) / 2
    return _local_to_world(obj, mid[0], mid[1], mid[2])


def label_frame(sim, renderer, targets: list, cam: CameraModel) -> tuple[list[dict], list[str]]:
    """(objects, negatives) for the frame the sim renders now. ``targets`` are scenes.Placed."""
    width, height = cam.width, cam.height
    pos, angle = render_pos(sim), float(sim.cur_angle)
    target_objs = [t.obj for t in targets]
    others = [o for o in sim.objects if o.visible and all(o is not t for t in target_objs)]
    ids = renderer.ids(target_objs + others)
    visible = np.bincount(ids.ravel(), minlength=len(target_objs) + len(others) + 1)
    alone = renderer.coverage(target_objs) if target_objs else np.zeros(0, np.int64)
    wide = renderer.coverage(target_objs, ZOOM) * ZOOM ** 2 if target_objs else np.zeros(0, np.int64)

    cam3 = cam.centre(pos, angle)
    cam_xy = np.array([cam3[0], -cam3[2]])
    fwd = np.array([math.cos(angle), math.sin(angle)])
    left = np.array([-math.sin(angle), math.cos(angle)])
    objects = []
    for k, item in enumerate(targets):
        if alone[k] == 0:
            continue  # not in the field of view even unoccluded
        obj, n_vis = item.obj, int(visible[k + 1])
        extends = wide[k] > alone[k] * EXTENDS_SLACK[0] + EXTENDS_SLACK[1]
        full = max(int(alone[k]), int(wide[k])) if extends else int(alone[k])
        box = None
        if n_vis:
            ys, xs = np.nonzero(ids == k + 1)
            box = [int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())]
        touches = box is not None and (box[0] <= 0 or box[1] <= 0 or box[2] >= width - 1 or box[3] >= height - 1)
        centre = object_centre3(obj)
        rel = np.array([centre[0], -centre[2]]) - cam_xy
        yaw = wrap_angle(float(obj.angle) - angle)
        distance = float(np.linalg.norm(rel))
        entry = {
            "class": item.cls, "box": box,
            "visible_fraction": round(min(n_vis / full, 1.0), 4) if full else 0.0,
            "truncated": bool(touches or extends),
            "distance_m": round(distance, DIGITS),
            "bearing_rad": round(math.atan2(float(rel @ left), float(rel @ fwd)), DIGITS),
            "yaw_rad": round(yaw, DIGITS),
            "rear_distance_m": None,
            "distance_bin": bins.distance_bin(distance), "rotation_bin": bins.rotation_bin(yaw),
            "has_marker": bool(item.has_marker), "leader": bool(item.leader),
        }
        if item.cls == "duckiebot":
            rear = _local_to_world(obj, float(obj.min_coords[0] * obj.scale), REAR_HEIGHT_M * obj.scale, 0.0)
            entry["rear_distance_m"] = round(float(np.linalg.norm(rear - cam3)), DIGITS)
        objects.append(entry)

    negatives = {negative_name(o.kind) for j, o in enumerate(others)
                 if visible[len(target_objs) + j + 1] >= NEGATIVE_MIN_PX}
    return objects, sorted(negatives)


def stop_line_in_view(cam: CameraModel, pos: np.ndarray, angle: float, approaches) -> bool:
    """A stop line (the end of a lane that runs into an intersection) within STOP_LINE_MAX_M ahead, in the image."""
    cam3 = cam.centre(pos, angle)
    for seg in approaches:
        end = np.array([seg.end[0], 0.0, -seg.end[1]])
        if np.hypot(end[0] - cam3[0], end[2] - cam3[2]) > STOP_LINE_MAX_M:
            continue
        uv, depth = cam.project(end[None], pos, angle)
        if depth[0] > 0.05 and 0 <= uv[0, 0] < cam.width and 0 <= uv[0, 1] < cam.height:
            return True
    return False
