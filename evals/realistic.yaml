name: realistic
description: >
  A leader that behaves like a robot: it pauses 1 s at every stop line, stops for 2 s about every 12 s and
  changes speed about every 6 s (+/- 40 %), on the six paper maps and four maps of the installed package the
  planner was never tuned on (4way, TTIC_ripltown, robotarium1, robotarium2), on seeds no tuning used.
  Lockstep, and four episodes in realtime; both trackers fused: ArUco cannot see a leader that stops side
  on just round a bend (its marker faces away), and with ArUco alone the follower ran into it twice in
  twelve episodes.
defaults:
  route: random:6
  trackers: [aruco, dolo]
  policy: fuse
  clock: lockstep
  max_frames: 6000       # stops make the route longer in time
  free_frames: 2400
  timeout_s: 1200
  leader:
    stop_line_pause_s: 1.0
    stop_every_s: 12
    stop_duration_s: 2.0
    speed_change_every_s: 6
    speed_jitter: 0.4
  # The follower obeys the rule too (Duckietown's traffic code: a full stop at the stop line): it stands
  # 0.5 s at rest at its own line, about 1.1 s from arriving (the planner's default is no stop, which keeps
  # the constant-speed suites' figures comparable), then catches the leader up.
  planner_set: {intersection.pause_s: 0.5}
matrix:
  maps: [ETH_large_intersect, ETH_small_intersect, loop_dyn_duckiebots, loop_obstacles, regress_4way_adam, udem1,
         4way, TTIC_ripltown, robotarium1, robotarium2]
  # Three seeds a map that no tuning ever used (the other suites and the benchmarks use 0-2): thirty
  # episodes of about 5 min each on 2 cores, about 80 min with --jobs 2.
  seeds: [11, 12, 13]
# The realtime clock (the robot's case): the sim steps at 30 frames per wall second and uses the latest
# Command; frames a service cannot keep up with are dropped. Run one at a time (--jobs 1): two sims share
# the two cores. The same episodes in lockstep are above, for the comparison.
episodes:
  - {map: udem1, seed: 11, clock: realtime, id: udem1_s11_realtime}
  - {map: ETH_small_intersect, seed: 11, clock: realtime, id: ETH_small_intersect_s11_realtime}
  - {map: 4way, seed: 11, clock: realtime, id: 4way_s11_realtime}
  - {map: robotarium2, seed: 11, clock: realtime, id: robotarium2_s11_realtime}
