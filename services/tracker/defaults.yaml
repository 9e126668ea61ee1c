# Tracker service defaults: one group per mode (services/tracker/modes.py).
# Override per run with --params FILE or --set a.b=value; a mode's options
# are shorthands for keys of its group (--marker-id is aruco.marker_id).

aruco:
  # Threads this mode may use (services/tracker/threads.py). One OpenCV thread:
  # the machine is shared, and one core already gives several hundred frames/s
  # at 640x480. A neural mode's group adds onnx_intra_op (onnxruntime's
  # intra-op threads).
  threads:
    opencv: 1
  # The leader's rear marker. null: the one shared/contract.py's LEADER_MARKER
  # says the sim draws (id 0, 5 cm black square, DICT_4X4_50), so the two cannot
  # drift apart; set a value only to follow another marker.
  marker_id: null
  marker_size_m: null     # the black square's side, without the white margin
  dictionary: null
  # Search a window around last frame's marker first: this much of the marker's
  # size on every side, and at least this many pixels across (0: whole frame always).
  roi_margin: 1.5
  roi_min_px: 48
  # Seconds of sim time a previous yaw stays good for choosing between the two
  # IPPE solutions.
  continuity_s: 0.5
  # Confidence heuristic: full size credit from this marker side, and a fit
  # term exp(-(reprojection error / this)^2).
  confidence_side_px: 30.0
  confidence_error_px: 1.0
  # Refine OpenCV's corners from the marker's four outer edges (services/tracker/edges.py):
  # removes cornerSubPix's inward pull of ~0.3 px, which made distances long.
  edge_refine: true
  # Re-fit each IPPE solution with the marker held upright (flat ground, vertical
  # mount): yaw and position only. Halves the yaw error beyond 0.5 m. Needs D empty.
  upright: true
  # The second IPPE solution is out when its squared residual exceeds the
  # best's by clear_chi2 * corner_noise_px^2 (see pose.Disambiguation);
  # otherwise continuity with the last yaw decides.
  disambiguation:
    corner_noise_px: 0.3
    clear_chi2: 9.0
  # Stated 1-sigma uncertainty (Target.*_sigma_*, estimator.Uncertainty), each divided by
  # sqrt(confidence), from docs/aruco.md's error against range: distance 0.4 cm median and
  # growing with the square of the range; yaw 2 deg near, 5.5 deg (p90 15) at 0.7-1.0 m.
  uncertainty:
    distance_m: 0.004
    distance_per_m2: 0.01
    bearing_rad: 0.002
    yaw_rad: 0.03
    yaw_per_m: 0.08
  # OpenCV DetectorParameters fields, by their OpenCV names; sub-pixel corner
  # refinement is always on.
  detector:
    # One adaptive-threshold pass instead of OpenCV's three (3, 13, 23 px): the
    # sim's marker is crisp, one window finds it from 0.1 m to beyond 1 m, and
    # the whole-frame search costs a third.
    adaptiveThreshWinSizeMin: 13
    adaptiveThreshWinSizeMax: 13
    cornerRefinementWinSize: 5
    cornerRefinementMaxIterations: 30
    cornerRefinementMinAccuracy: 0.01

dolo:
  # One onnxruntime intra-op thread: the shipped model takes ~10 ms a frame on one core
  # (benchmarks/dolo_latency.py), and the sim, lane and ArUco need the other.
  threads:
    opencv: 1
    onnx_intra_op: 1
  model: models/dolo.onnx   # relative to the working directory, else to the repository
  conf_threshold: 0.25      # detections below this score are not reported (YOLOv5's default)
  leader_class: duckiebot
  leader_min_score: 0.40    # a duckiebot below this score is never taken for the leader
  histogram_bins: [16, 8]   # hue x saturation, the appearance association compares
  # A leader whose box comes this close to the image's left or right side is tracked but not
  # measured (found=false): cut by the side, its box centre and distance are off towards the
  # middle. -1 (the default): measure it anyway. At 2 px the follower lost the gap more often in
  # bends (ETH_large_intersect seeds 0 and 1: 83 and 74 % in band against 90 and 87 % without it)
  # and it did not keep it off the road in loop_obstacles' S-bend.
  edge_margin_px: -1
  # Which duckiebot is the leader (services/tracker/association.py).
  association:
    gate_m: 0.20
    gate_speed_mps: 0.8       # the gate grows by this per second unseen ...
    gate_speed_ego_mps: 0.2   # ... or by this when our own motion is known (planner.cmd, ego_motion.py): the
                              # prediction carries the leader on at its speed, so what is unknown is a change of it
                              # (a stop from 0.2 m/s) and its turning. At 0.4 a false "duckiebot" on the image's
                              # other side, 0.5 m from the prediction 1.0 s after the leader left the view, became
                              # the leader (fused6 regress_4way_adam seed 1); at 0.3 a robot on the left, 0.45 m from
                              # the prediction of a leader lost to the right 1 s before, did, and the follower
                              # steered off the lane after it (realistic, loop_obstacles seed 13: 80 % in band and
                              # 14.5 s over a line; 0.2: 95 %, 1.0 s)
    lost_after_s: 0.7
    memory_s: 2.0           # after losing the leader, only a robot at its range is taken (the range gate below)
    expect_x_m: 0.45        # the follow gap: where the leader is when we first lock on
    expect_y_m: 0.0
    acquire_max_m: 1.5
    weight_position: 1.0
    weight_overlap: 0.5
    weight_appearance: 0.5
    range_gate_m: 0.08      # the range may differ from the track's last (or, our motion known, its prediction)
                            # by this ... (DOLO's range error is 1.6 cm median within 1 m: 0.08 is 5 of it.
                            # At 0.12 a leader cut by the image's side, placed 0.13 m farther each frame,
                            # walked the track out to a robot 1 m ahead: loop_dyn_duckiebots seed 0)
    range_rate_mps: 0.35    # ... growing by this per second unseen (bearing swings as we turn; range does not)
    range_rate_ego_mps: 0.20  # ... or by this, our motion known: the prediction carries the robot on at its own
                            # speed, only a change of it is unknown (a stop from 0.2 m/s). At 0.35 a parked robot
                            # 0.4 m beyond the leader lost in an S bend, 0.9 s unseen, was taken for it; the
                            # follower sped after it and ran into it (realistic, loop_dyn_duckiebots seed 11)
    strong_score: 0.65      # a lock, or a track found again after refind_after_s unseen, needs this score
                            # (the sign DOLO took for the leader: 0.43 median, 0.63 at most; a whole robot
                            # in tests/data scores 0.68, the leader 0.96 median, p10 0.75);
    refind_after_s: 0.1     # a track seen within it goes on with any duckiebot above leader_min_score
    confirm_hits: 3         # a new track is a lock only after this many strong detections in a row (gaps up
                            # to refind_after_s): one frame's false robot does not take the lost leader's place
    velocity_smoothing: 0.5
    velocity_smoothing_ego: 0.1  # the robot's velocity over the ground (our motion compensated) changes slowly
    predict_max_s: 0.7           # ... and is carried on for at most this long unseen
    max_speed_mps: 1.5
  # Stated 1-sigma uncertainty (Target.*_sigma_*, estimator.Uncertainty), each divided by
  # sqrt(score): the shipped model's distance error is 1.6 cm median within 1 m and grows
  # with range, its yaw 9.6 deg.
  uncertainty:
    distance_m: 0.01
    distance_per_m: 0.03
    bearing_rad: 0.02
    yaw_rad: 0.2
