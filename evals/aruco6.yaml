name: aruco6
description: >
  dolo6's episodes (the paper's six maps x 3 seeds, the constant-speed leader, lockstep, routes of
  random:4) following with ArUco alone, so that DOLO alone (dolo6), ArUco alone (this) and both fused
  (fused6) are compared on the same routes. paper6 is ArUco on longer routes (random:6).
defaults:
  route: random:4
  trackers: [aruco]
  clock: lockstep
  max_frames: 4500
  free_frames: 1800      # loop_dyn_duckiebots and loop_obstacles have no intersection: a free route this long
matrix:
  maps: [ETH_large_intersect, ETH_small_intersect, loop_dyn_duckiebots, loop_obstacles, regress_4way_adam, udem1]
  seeds: [0, 1, 2]
