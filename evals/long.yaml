name: long
description: >
  Routes of 20 intersections or more (random:22 leaves >= 20 after a bad start), the constant-speed leader,
  lockstep, ArUco: does lane keeping and turn memory hold over a long drive (the paper's drifted off the map)?
defaults:
  route: random:22
  trackers: [aruco]
  clock: lockstep
  max_frames: 15000      # 500 s of sim time
  timeout_s: 2400
  frames: {every: 30}
matrix:
  maps: [ETH_large_intersect, ETH_small_intersect, regress_4way_adam, udem1]
  seeds: [0]
