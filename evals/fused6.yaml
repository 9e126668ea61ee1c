name: fused6
description: >
  dolo6's episodes (the paper's six maps x 3 seeds, the constant-speed leader, lockstep, routes of
  random:4) with both trackers running and the planner's fuse policy: each fresh Target updates the
  leader filter weighted by the sigmas its tracker states (docs/dolo_tracker.md). Issue 13's
  acceptance: fused at least as good as the better of DOLO alone (dolo6) and ArUco alone.
defaults:
  route: random:4
  trackers: [aruco, dolo]
  policy: fuse
  clock: lockstep
  max_frames: 4500
  free_frames: 1800      # loop_dyn_duckiebots and loop_obstacles have no intersection: a free route this long
matrix:
  maps: [ETH_large_intersect, ETH_small_intersect, loop_dyn_duckiebots, loop_obstacles, regress_4way_adam, udem1]
  seeds: [0, 1, 2]
