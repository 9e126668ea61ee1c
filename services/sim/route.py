"""The right-lane graph of a map and a route through it, in plain numpy.

Every drivable tile carries right-lane Bézier curves (2 on a straight or curve
tile, 6 on a 3-way, 12 on a 4-way). A curve's successors are the curves that
start where it ends; more than one means an intersection, where the route's
turn picks. The route is a list of curves walked by arc length, so a robot
knows its place as (segment, s) and never has to ask the simulator's
``closest_curve_point``, which picks a curve by heading alone and is ambiguous
inside intersections.

Planar frame throughout: x = sim x, y = -sim z, heading counter-clockwise
from +x (the same as ``schema.Pose2D``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from shared.geometry import wrap_angle

INTERSECTION_KINDS = ("3way_left", "3way_right", "4way")
TURNS = {"L": "LEFT", "S": "STRAIGHT", "R": "RIGHT"}
SAMPLES = 48  # per curve; the longest curve is ~0.7 m, so ~1.5 cm between samples
JOIN_TOL = 0.01  # of a tile: a curve starts where its predecessor ends


class RouteError(ValueError):
    """A route that cannot be driven on this map."""


@dataclass(frozen=True)
class Obstacle:
    """A static map object's collision footprint: a convex polygon, planar frame."""

    name: str  # e.g. "barrier at (1.60, -3.07)"
    corners: np.ndarray  # (K, 2)


def distance_to_polygon(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Distance from each point (N, 2) to a convex polygon (K, 2); 0 inside it."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    corners = np.asarray(corners, dtype=float)
    edges = np.roll(corners, -1, axis=0) - corners
    area2 = float(np.sum(corners[:, 0] * np.roll(corners[:, 1], -1) - np.roll(corners[:, 0], -1) * corners[:, 1]))
    inside = np.ones(len(points), dtype=bool)
    nearest = np.full(len(points), np.inf)
    for a, e in zip(corners, edges):
        rel = points - a
        inside &= np.sign(area2) * (e[0] * rel[:, 1] - e[1] * rel[:, 0]) >= 0.0
        f = np.clip(rel @ e / max(float(e @ e), 1e-12), 0.0, 1.0)
        nearest = np.minimum(nearest, np.linalg.norm(rel - f[:, None] * e, axis=1))
    return np.where(inside, 0.0, nearest)


def planar(points3) -> np.ndarray:
    """Simulator [x, 0, z] points to planar (x, -z)."""
    p = np.asarray(points3, dtype=float)
    return np.stack([p[..., 0], -p[..., 2]], axis=-1)


def is_intersection(kind: str) -> bool:
    return kind in INTERSECTION_KINDS


def _bezier(ctrl: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = t[:, None]
    u = 1.0 - t
    p = u**3 * ctrl[0] + 3 * u**2 * t * ctrl[1] + 3 * u * t**2 * ctrl[2] + t**3 * ctrl[3]
    d = 3 * u**2 * (ctrl[1] - ctrl[0]) + 6 * u * t * (ctrl[2] - ctrl[1]) + 3 * t**2 * (ctrl[3] - ctrl[2])
    return p, d


@dataclass(eq=False)
class Segment:
    """One right-lane curve on one tile, sampled by arc length."""

    tile: tuple[int, int]
    index: int  # which of the tile's curves
    kind: str  # the tile's kind
    ctrl: np.ndarray  # (4, 2) planar control points
    points: np.ndarray = field(init=False)  # (SAMPLES, 2)
    headings: np.ndarray = field(init=False)  # (SAMPLES,)
    cum: np.ndarray = field(init=False)  # (SAMPLES,) arc length at each sample
    length: float = field(init=False)
    turn: str = field(init=False)  # LEFT | RIGHT | STRAIGHT by the heading change

    def __post_init__(self):
        t = np.linspace(0.0, 1.0, SAMPLES)
        self.points, d = _bezier(self.ctrl, t)
        self.headings = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        steps = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(steps)])
        self.length = float(self.cum[-1])
        change = self.headings[-1] - self.headings[0]
        self.turn = "LEFT" if change > math.pi / 4 else "RIGHT" if change < -math.pi / 4 else "STRAIGHT"

    @property
    def in_intersection(self) -> bool:
        return is_intersection(self.kind)

    @property
    def start(self) -> np.ndarray:
        return self.points[0]

    @property
    def end(self) -> np.ndarray:
        return self.points[-1]

    def at(self, s: float) -> tuple[np.ndarray, float]:
        """Point and heading at arc length ``s`` (clamped to the curve)."""
        s = min(max(s, 0.0), self.length)
        k = int(np.searchsorted(self.cum, s, side="right")) - 1
        k = min(max(k, 0), SAMPLES - 2)
        span = self.cum[k + 1] - self.cum[k]
        f = (s - self.cum[k]) / span if span > 0 else 0.0
        point = self.points[k] + f * (self.points[k + 1] - self.points[k])
        heading = self.headings[k] + f * (self.headings[k + 1] - self.headings[k])
        return point, wrap_angle(float(heading))

    def closest(self, xy: np.ndarray) -> tuple[float, float, float, float]:
        """(s, signed offset + left, lane heading, distance) of the curve point nearest ``xy``."""
        d = self.points - xy
        k = int(np.argmin(np.einsum("ij,ij->i", d, d)))
        # refine on the neighbouring chord: samples are ~1.5 cm apart
        best = None
        for a in (k - 1, k):
            if a < 0 or a >= SAMPLES - 1:
                continue
            p0, p1 = self.points[a], self.points[a + 1]
            seg = p1 - p0
            f = float(np.clip(np.dot(xy - p0, seg) / max(np.dot(seg, seg), 1e-12), 0.0, 1.0))
            q = p0 + f * seg
            dist2 = float(np.dot(xy - q, xy - q))
            if best is None or dist2 < best[0]:
                best = (dist2, a, f, q)
        _, a, f, q = best
        s = float(self.cum[a] + f * (self.cum[a + 1] - self.cum[a]))
        heading = float(self.headings[a] + f * (self.headings[a + 1] - self.headings[a]))
        left = np.array([-math.sin(heading), math.cos(heading)])
        return s, float(np.dot(xy - q, left)), wrap_angle(heading), math.sqrt(best[0])


class LaneGraph:
    """All right-lane curves of a map and which follows which."""

    def __init__(self, tiles: Sequence[dict], tile_size: float):
        """``tiles``: the simulator's drivable tile dicts (coords, kind, curves)."""
        self.tile_size = tile_size
        self.segments: list[Segment] = []
        self.by_tile: dict[tuple[int, int], list[Segment]] = {}
        self.kinds: dict[tuple[int, int], str] = {}
        for tile in tiles:
            coords = tuple(int(c) for c in tile["coords"])
            self.kinds[coords] = tile["kind"]
            for index, curve in enumerate(tile["curves"]):
                seg = Segment(coords, index, tile["kind"], planar(curve))
                self.segments.append(seg)
                self.by_tile.setdefault(coords, []).append(seg)
        starts = np.array([s.start for s in self.segments])
        self._next: dict[int, list[Segment]] = {}
        for seg in self.segments:
            gaps = np.linalg.norm(starts - seg.end, axis=1)
            self._next[id(seg)] = [self.segments[k] for k in np.flatnonzero(gaps < JOIN_TOL * tile_size)
                                   if self.segments[k].tile != seg.tile]
        self.blocked: dict[int, Obstacle] = {}  # id(segment) -> the object in its way
        self._dead: set[int] = set()  # blocked, or every way on from it ends at a blocked one
        self._choices: dict[int, dict[int, int]] = {}  # cap -> id(segment) -> choices_ahead, cached

    def successors(self, seg: Segment) -> list[Segment]:
        return self._next[id(seg)]

    def block(self, obstacles: Sequence[Obstacle], clearance_m: float) -> None:
        """Mark the lanes that static objects stand in: a robot on the lane centre would pass
        closer than ``clearance_m`` (half its width plus a margin) to the object's footprint.

        A lane is *dead* when it is blocked or when every way on from it reaches a blocked lane
        before it can turn away: routes and starts keep off dead lanes, so a scripted leader
        never drives through a barrier (the follower has no obstacle avoidance; it follows)."""
        self.blocked = {}
        for seg in self.segments:
            for obstacle in obstacles:
                if float(distance_to_polygon(seg.points, obstacle.corners).min()) < clearance_m:
                    self.blocked[id(seg)] = obstacle
                    break
        dead = set(self.blocked)
        changed = True
        while changed:  # the greatest set of lanes from which some way on never meets a blocked one
            changed = False
            for seg in self.segments:
                ways_on = self.successors(seg)  # a lane that simply ends is the route's problem, not ours
                if id(seg) not in dead and ways_on and all(id(n) in dead for n in ways_on):
                    dead.add(id(seg))
                    changed = True
        self._dead = dead
        self._choices = {}

    def choices_ahead(self, seg: Segment, cap: int) -> int:
        """How many intersections with a choice a drive on from the end of ``seg`` can still pass (on clear
        lanes), counted up to ``cap``: what a random route needs so that it never turns into a dead end
        with turns still to take. On a map whose roads close into loops it is ``cap`` everywhere."""
        if cap not in self._choices:
            reach = {id(s): 0 for s in self.segments}
            changed = True
            while changed:  # grows monotonically towards its cap, so it ends; loops reach the cap
                changed = False
                for s in self.segments:
                    ways_on = self.successors(s)
                    choice = 1 if len(ways_on) > 1 else 0
                    best = max((min(cap, reach[id(n)] + choice) for n in ways_on if self.drivable(n)), default=0)
                    if best > reach[id(s)]:
                        reach[id(s)], changed = best, True
            self._choices[cap] = reach
        return self._choices[cap][id(seg)]

    def drivable(self, seg: Segment) -> bool:
        """Not blocked, and some way on from it stays clear."""
        return id(seg) not in self._dead

    def blocker(self, seg: Segment) -> Optional[Obstacle]:
        """The object that blocks this lane or, for a dead lane, the first one every way on meets."""
        seen, frontier = set(), [seg]
        while frontier:
            nxt = []
            for s in frontier:
                if id(s) in self.blocked:
                    return self.blocked[id(s)]
                if id(s) not in seen:
                    seen.add(id(s))
                    nxt.extend(self.successors(s))
            frontier = nxt
        return None

    def tile_of(self, xy: np.ndarray) -> tuple[int, int]:
        """Tile indices (i, j) of a planar point (j grows with -y, as the map rows)."""
        return int(math.floor(xy[0] / self.tile_size)), int(math.floor(-xy[1] / self.tile_size))

    def lane_pose(self, xy: np.ndarray, heading: float) -> Optional[tuple[Segment, float, float, float]]:
        """The right-lane curve a robot at ``xy`` heading ``heading`` is driving:
        (segment, s, signed offset + left, heading error + left), or None off
        the road or facing against every lane. Inside an intersection the
        nearest curve whose direction agrees with the heading wins."""
        best = None
        for seg in self.by_tile.get(self.tile_of(xy), ()):
            s, offset, lane_heading, dist = seg.closest(xy)
            error = wrap_angle(heading - lane_heading)
            if abs(error) > math.radians(80):
                continue
            score = dist + 0.05 * abs(error)
            if best is None or score < best[0]:
                best = (score, seg, s, offset, error)
        return None if best is None else best[1:]

    def intersections(self) -> list[tuple[int, int]]:
        return sorted(t for t, k in self.kinds.items() if is_intersection(k))


@dataclass
class Place:
    """Where a point on a path is."""

    index: int  # segment index in the path
    s: float  # arc length from the path's start
    point: np.ndarray
    heading: float


class Path:
    """A chain of segments with their turns, walked by arc length."""

    def __init__(self, segments: list[Segment], turns: list[str], start: float = 0.0):
        """``start``: how far into the first segment arc length 0 lies."""
        if not segments:
            raise RouteError("empty path")
        self.segments = segments
        self.turns = turns  # the turn taken at each intersection, in order
        self.offsets = np.concatenate([[0.0], np.cumsum([s.length for s in segments])]) - start
        self.length = float(self.offsets[-1])

    def index_at(self, s: float) -> int:
        k = int(np.searchsorted(self.offsets, s, side="right")) - 1
        return min(max(k, 0), len(self.segments) - 1)

    def at(self, s: float) -> Place:
        k = self.index_at(s)
        point, heading = self.segments[k].at(s - self.offsets[k])
        return Place(k, float(s), point, heading)

    def locate(self, xy: np.ndarray, hint: int) -> tuple[int, float, float, float]:
        """(index, s, offset + left, lane heading) of the nearest path point,
        searched near segment ``hint`` so a crossing curve never steals it."""
        best, best_dist = None, math.inf
        for k in range(max(hint - 1, 0), min(hint + 3, len(self.segments))):
            s, offset, heading, dist = self.segments[k].closest(xy)
            if dist <= best_dist + 1e-9:  # at a shared end the later segment wins: progress
                best, best_dist = (k, float(self.offsets[k] + s), offset, heading), dist
        return best

    def entries(self) -> list[tuple[float, Segment]]:
        """Arc length where each intersection segment begins (its stop line)."""
        return [(float(self.offsets[k]), seg) for k, seg in enumerate(self.segments)
                if seg.in_intersection and (k == 0 or not self.segments[k - 1].in_intersection)]


def parse_route(spec: str) -> tuple[Optional[list[str]], int]:
    """``"LSRL"`` -> (["LEFT", "STRAIGHT", ...], 0); ``"random:6"`` -> (None, 6);
    ``""`` -> ([], 0) (no turns: drive a set length, straight where it can)."""
    spec = (spec or "").strip()
    if spec.lower().startswith("random"):
        _, _, count = spec.partition(":")
        try:
            n = int(count) if count else 6
        except ValueError:
            raise RouteError(f"route {spec!r}: write random:N with N a number of turns") from None
        if n < 1:
            raise RouteError(f"route {spec!r}: N must be at least 1")
        return None, n
    bad = [c for c in spec.upper() if c not in TURNS]
    if bad:
        raise RouteError(f"route {spec!r}: letters must be L, S or R (or random:N), got {''.join(bad)!r}")
    return [TURNS[c] for c in spec.upper()], 0


def plan(graph: LaneGraph, start: Segment, spec: str, rng: np.random.Generator,
         min_length_m: float = 0.0, tail_segments: int = 2, max_segments: int = 2000,
         min_tail_m: float = 1.0) -> Path:
    """Walk the lane graph from ``start``, taking the route's turn at each
    intersection, then ``tail_segments`` more so the last turn is completed
    with room to stop. With no turns, drive at least ``min_length_m``.

    The tail is at least ``min_tail_m`` long (it goes on through an intersection,
    straight where it can, rather than stop short of one): a leader that stops
    a tile past its last intersection holds a follower, a gap behind, on that
    intersection's exit edge, and the follower never leaves it."""
    wanted, n_random = parse_route(spec)
    total_turns = n_random if wanted is None else len(wanted)
    if total_turns and not graph.intersections():
        raise RouteError(f"route {spec!r} needs {total_turns} turns, but this map has no intersection on its roads "
                         "(route '' drives without turns)")
    # When the road layout alone (no object blocks a lane) cannot give the turns from here, say so at once;
    # a lane blocked by an object is left to the walk, whose error names the object.
    if (wanted is None and not graph.blocked
            and graph.choices_ahead(start, n_random) < n_random):
        raise RouteError(f"no route of {n_random} turns from tile {start.tile}: every drive from there reaches "
                         f"a dead end after at most {graph.choices_ahead(start, n_random)} "
                         "intersections")
    segments, turns = [start], []
    tail = None  # segments left once every turn is taken
    tail_m = 0.0  # length driven since the tail began
    length = start.length
    while len(segments) < max_segments:
        if tail is None and len(turns) >= total_turns and not segments[-1].in_intersection:
            if length >= min_length_m or total_turns > 0:
                tail = tail_segments
        if tail is not None:
            if tail <= 0 and tail_m >= min_tail_m:
                break
            tail -= 1
        options = graph.successors(segments[-1])
        clear = [seg for seg in options if graph.drivable(seg)]
        if tail is not None and any(seg.in_intersection for seg in options):
            if tail_m >= min_tail_m:
                break  # the tail ends at the next stop line: never half an intersection
            # too short to stop in: through this intersection, then on
        if not options:
            if len(turns) < total_turns:
                raise RouteError(f"the lane ends at tile {segments[-1].tile} before the route's "
                                 f"{len(turns) + 1}th turn")
            break
        if not clear:
            obstacle = graph.blocker(options[0])
            raise RouteError(f"the lane from tile {segments[-1].tile} is blocked by "
                             f"{obstacle.name if obstacle else 'a static object'}")
        if len(options) == 1:
            nxt = options[0]
        else:
            legal = {seg.turn: seg for seg in options}
            open_ = {seg.turn: seg for seg in clear}
            if len(turns) < total_turns:
                if wanted is None:
                    # Only ways that still pass the turns left after this one: a random route never
                    # drives into a dead end with turns to take (on looped roads every way does).
                    left = total_turns - len(turns) - 1
                    ways = sorted(t for t, seg in open_.items() if graph.choices_ahead(seg, left) >= left)
                    ways = ways or sorted(open_)  # none does: the walk goes on and says where the road ends
                    turn = ways[int(rng.integers(len(ways)))]
                else:
                    turn = wanted[len(turns)]
                    if turn not in legal:
                        raise RouteError(
                            f"turn {len(turns) + 1} of the route is {turn}, but at intersection tile "
                            f"{options[0].tile} the legal turns are {', '.join(sorted(legal))}")
                    if turn not in open_:
                        obstacle = graph.blocker(legal[turn])
                        raise RouteError(
                            f"turn {len(turns) + 1} of the route is {turn} at intersection tile {options[0].tile}, "
                            f"but that way is blocked by {obstacle.name if obstacle else 'a static object'}; "
                            f"open turns there: {', '.join(sorted(open_))}")
            else:  # past the route (free driving): straight where it can
                turn = "STRAIGHT" if "STRAIGHT" in open_ else sorted(open_)[int(rng.integers(len(open_)))]
            nxt = open_[turn]
            turns.append(turn)
        segments.append(nxt)
        length += nxt.length
        if tail is not None:
            tail_m += nxt.length
            if nxt.in_intersection:  # went through one more: the room to stop starts after it
                tail_m, tail = 0.0, max(tail, 1)
    else:
        raise RouteError(f"no route with {total_turns} turns within {max_segments} tiles: does this map have "
                         f"reachable intersections? ({len(graph.intersections())} intersection tiles)")
    return Path(segments, turns)
