name: smoke
description: One short lockstep episode (one turn, ArUco), every frame's messages and a frame in 5 recorded; the tests run it.
defaults:
  trackers: [aruco]
  clock: lockstep
  timeout_s: 300
  frames: {every: 5}
episodes:
  - {map: udem1, seed: 0, route: random:1, max_frames: 300, id: udem1_one_turn}   # 10 s: one intersection
