"""How an episode went, from ground truth alone: the sim's own scorecard.

Fed every GroundTruth the sim publishes; knows nothing of the planner. It
counts the intersections each robot has left with the turn taken, compares
the follower's k-th turn with the leader's k-th, counts collision and
off-road onsets, and the share of frames with the gap in the band
(shared.contract.FOLLOW_GAP, the gap the planner keeps). Each frame's
notable moments come back as events (data, with the progress line the sim
prints as ``text()``), and the whole summary on exit (also as JSON for
benchmarks). Pure Python: it runs in both environments.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal, Optional, Union

from shared.contract import FOLLOW_GAP, GapSpec


def _tile_text(tile: Optional[tuple[int, ...]]) -> str:
    return "?" if tile is None else str(tile)


@dataclass(frozen=True)
class IntersectionLeft:
    """The follower left its ``index``-th intersection (1-based)."""

    index: int
    follower_turn: str  # "?" when the sim did not know the turn
    leader_turn: str  # the leader's turn at its index-th intersection; "?" if it has not left it
    agreed: bool
    gap_m: float
    stamp: float

    def text(self) -> str:
        return (f"intersection {self.index} done: follower {self.follower_turn}, leader {self.leader_turn} "
                f"({'agreed' if self.agreed else 'DISAGREED'}), gap {self.gap_m:.2f} m")


@dataclass(frozen=True)
class Onset:
    """The follower started touching something (the ``index``-th collision) or left the road (the ``index``-th time)."""

    kind: Literal["collision", "off_road"]  # as the sim's EpisodeEvent kinds
    index: int
    tile: Optional[tuple[int, ...]]
    stamp: float
    what: str = ""  # a collision's: "leader", "barrier at (1.60, -3.07)", or "?"

    def text(self) -> str:
        where = f"on tile {_tile_text(self.tile)} at t {self.stamp:.1f} s"
        if self.kind == "collision":
            return f"COLLISION {self.index}: follower touches {self.what} {where}"
        return f"OFF ROAD {self.index}: follower left the road {where}"


SummaryEvent = Union[IntersectionLeft, Onset]


@dataclass
class EpisodeSummary:
    gap_target_m: float = FOLLOW_GAP.target_m
    gap_band_m: float = FOLLOW_GAP.band_m
    warmup_s: float = 1.0  # the start (the robots placed, not yet moving) is not scored
    map_name: str = ""
    seed: int = 0
    route: str = ""
    frames: int = 0
    sim_time_s: float = 0.0
    leader_turns: list[str] = field(default_factory=list)
    follower_turns: list[str] = field(default_factory=list)
    collisions: int = 0
    collision_frames: int = 0
    off_road: int = 0
    gap_frames: int = 0
    gap_in_band_frames: int = 0
    route_done: bool = False
    collided_with: list[str] = field(default_factory=list)  # one "t 12.3 s, tile (2, 5): barrier at (..)" per onset
    _collided: bool = False
    _off: bool = False

    @property
    def gap(self) -> GapSpec:
        return GapSpec(self.gap_target_m, self.gap_band_m)

    def add(self, truth) -> list[SummaryEvent]:
        """Fold in one frame; returns its events (intersections the follower left, collision and off-road onsets)."""
        events: list[SummaryEvent] = []
        self.frames += 1
        self.sim_time_s = float(truth.stamp)
        for ev in truth.events:
            if ev.kind != "leave":
                continue
            if ev.robot == "leader":
                self.leader_turns.append(ev.turn or "?")
            elif ev.robot == "follower":
                self.follower_turns.append(ev.turn or "?")
                k = len(self.follower_turns)
                lead = self.leader_turns[k - 1] if k <= len(self.leader_turns) else "?"
                events.append(IntersectionLeft(index=k, follower_turn=ev.turn or "?", leader_turn=lead,
                                               agreed=ev.turn == lead, gap_m=truth.leader_distance_m,
                                               stamp=truth.stamp))
        tile = tuple(truth.tile) if truth.tile else None
        if truth.collision and not self._collided:
            self.collisions += 1
            what = getattr(truth, "collision_with", "") or "?"
            self.collided_with.append(f"t {truth.stamp:.1f} s, tile {_tile_text(tile)}: {what}")
            events.append(Onset("collision", self.collisions, tile, truth.stamp, what=what))
        self.collision_frames += int(bool(truth.collision))
        if truth.off_road and not self._off:
            self.off_road += 1
            events.append(Onset("off_road", self.off_road, tile, truth.stamp))
        self._collided, self._off = bool(truth.collision), bool(truth.off_road)
        if truth.stamp >= self.warmup_s:
            self.gap_frames += 1
            self.gap_in_band_frames += int(self.gap.in_band(truth.leader_distance_m))
        self.route_done = self.route_done or bool(truth.route_done)
        return events

    @property
    def intersections(self) -> int:
        return len(self.follower_turns)

    @property
    def turns_agreed(self) -> int:
        return sum(f == lead for f, lead in zip(self.follower_turns, self.leader_turns))

    @property
    def gap_in_band(self) -> float:
        return self.gap_in_band_frames / self.gap_frames if self.gap_frames else 0.0

    @property
    def follower_caught_up(self) -> bool:
        """The follower has left as many intersections as the leader."""
        return len(self.follower_turns) >= len(self.leader_turns)

    def as_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if not k.startswith("_")}
        out.update(intersections=self.intersections, turns_agreed=self.turns_agreed,
                   gap_in_band=round(self.gap_in_band, 4))
        return out

    def text(self) -> str:
        return (f"summary: {self.map_name} seed {self.seed} route {self.route}: "
                f"{self.intersections} intersections (leader {len(self.leader_turns)}), "
                f"turns agreed {self.turns_agreed}/{self.intersections} "
                f"[follower {' '.join(t[0] for t in self.follower_turns) or '-'} | "
                f"leader {' '.join(t[0] for t in self.leader_turns) or '-'}], "
                f"collisions {self.collisions}, off-road {self.off_road}, "
                f"gap in band ({self.gap_target_m:.2f} +/- {self.gap_band_m:.2f} m) {self.gap_in_band:.0%}, "
                f"{self.frames} frames, {self.sim_time_s:.1f} s sim time")
