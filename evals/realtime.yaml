name: realtime
description: >
  The robot's case: the sim steps at 30 frames per wall second and uses the latest Command (a stale one
  stops the robot); frames the pipeline cannot keep up with are dropped, and latency is what it is on this
  machine. Constant-speed leader, ArUco, routes of 4 turns.
defaults:
  route: random:4
  trackers: [aruco]
  clock: realtime
  rate: 30
  max_frames: 4500
  free_frames: 1800
  timeout_s: 400
matrix:
  maps: [ETH_large_intersect, ETH_small_intersect, regress_4way_adam, udem1]
  seeds: [0]
