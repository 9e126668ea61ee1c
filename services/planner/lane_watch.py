"""Lane bookkeeping: how long the lane estimate has been missing, and the road grid from good estimates."""

from __future__ import annotations

import math
from typing import Optional

from services.planner.params import Road
from services.planner.road import RoadGrid
from shared import schema
from shared.geometry import wrap_angle
from shared.odometry import Pose


class LaneWatch:
    def __init__(self, p: Road):
        self.p = p
        # The roads' directions in the odometry frame, from good lane estimates.
        self.grid = RoadGrid(variance=math.radians(p.start_sigma_deg) ** 2)
        self.invalid_since: Optional[float] = None  # frame time the lane estimate went missing
        self._last_motion: Optional[tuple[float, float]] = None  # (heading, odometry distance) last frame

    def note(self, guided: bool, now: float) -> None:
        """Start or stop the lane-lost clock. ``guided``: a valid lane estimate, or something that steers
        instead (an intersection path, the leader's trail)."""
        if guided:
            # Inside an intersection the path needs no lane; the clock starts again on the exit road.
            self.invalid_since = None
        elif self.invalid_since is None:
            self.invalid_since = now

    def invalid_for(self, now: float) -> Optional[float]:
        return None if self.invalid_since is None else now - self.invalid_since

    def fold_in(self, lane: schema.LaneEstimate, pose: Pose, distance: float, straight: bool,
                along_grid: bool) -> None:
        """A good lane estimate on straight road moves the grid and leaves a lane-centre point.

        ``straight``: our yaw rate says we drive straight on (PlannerParams.driving). ``along_grid``: we are
        in a lane state and on no intersection path; in bends and intersections, and on weak estimates, the
        lane is not along the grid.
        """
        p = self.p
        if self._last_motion is not None:
            turned = abs(wrap_angle(pose.theta - self._last_motion[0]))
            self.grid.predict(turned, distance - self._last_motion[1], p.drift_per_rad,
                              math.radians(p.drift_deg_per_sqrt_m) ** 2)
        self._last_motion = (pose.theta, distance)
        good = (self.confident(lane) and abs(lane.heading_rad) < p.max_heading_rad
                and straight
                and (lane.stop_line_distance_m is None or lane.stop_line_distance_m > p.min_stop_line_m))
        if not good or not along_grid:
            return
        road_theta = pose.theta - lane.heading_rad
        if not self.grid.fold_in(road_theta, math.radians(p.heading_sigma_deg) ** 2, p.gate_sigmas):
            return  # not along the grid: nor is its lane centre a point on a grid road
        road = self.grid.road(road_theta)
        d = lane.lateral_offset_m  # the lane centre is d to our right
        self.grid.centre = (pose.x + d * math.sin(road), pose.y - d * math.cos(road), distance, road)

    def confident(self, lane: schema.LaneEstimate, min_confidence: Optional[float] = None) -> bool:
        """Status ok and at least ``min_confidence`` (default ``road.min_confidence``: an estimate the road may
        be taken from)."""
        least = self.p.min_confidence if min_confidence is None else min_confidence
        return lane.valid and lane.status == "ok" and lane.confidence >= least

    def grid_lane(self, pose: Pose, distance: float,
                  lane: Optional[schema.LaneEstimate] = None) -> tuple[float, Optional[float]]:
        """The grid road we are on, and our offset from the remembered lane centre (None: too old). The road is
        the grid direction nearest the one a good ``lane`` estimate (status ok, ``road.min_confidence``) puts
        the road in, else nearest our heading: a follower that reached its stop line 54 deg off the road
        (robotarium2 seed 11) had the cross street nearer its heading, laid its STRAIGHT along it and left the
        road. Not a weak one: at a 3-way's line an estimate 74-80 deg off at confidence 0.1-0.4 (the lines of
        the cross street) laid a RIGHT along the cross street, and the follower spun round through the
        intersection (ETH_large_intersect seed 11)."""
        hint = pose.theta - lane.heading_rad if lane is not None and self.confident(lane) else pose.theta
        road = self.grid.road(hint)
        return road, self.grid.offset_of(pose.x, pose.y, road, distance, self.p.memory_m)

    def new_street(self) -> None:
        """Through an intersection: the remembered lane centre belongs to the street left behind."""
        self.grid.centre = None
