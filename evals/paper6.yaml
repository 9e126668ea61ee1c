name: paper6
description: >
  The paper's six maps x 3 seeds with the constant-speed leader (0.2 m/s, never stops), ArUco tracker,
  lockstep: what benchmarks/follow.py ran, so its figures stay comparable (docs/follow.md).
defaults:
  route: random:6        # 6 turns leave >= 4 after a bad start
  trackers: [aruco]
  clock: lockstep
  max_frames: 4500
  free_frames: 1800      # loop_dyn_duckiebots and loop_obstacles have no intersection: a free route this long
matrix:
  maps: [ETH_large_intersect, ETH_small_intersect, loop_dyn_duckiebots, loop_obstacles, regress_4way_adam, udem1]
  seeds: [0, 1, 2]
