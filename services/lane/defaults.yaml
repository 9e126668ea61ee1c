# Lane detector parameters. Override per run: --params FILE or --set group.key=value.
# HSV is OpenCV's: hue 0..180, saturation and value 0..255.

image:
  process_width: 320      # frames are resized to this width first (aspect kept): 640x480 costs 4x more
  max_distance_m: 0.9     # rows above where the ground is this far ahead are cropped off

colors:
  yellow: {lower: [18, 70, 110], upper: [36, 255, 255]}
  white: {lower: [0, 0, 150], upper: [180, 60, 255]}
  # Red wraps around hue 0, so it is two ranges.
  red: {lower: [0, 110, 100], upper: [8, 255, 255], lower2: [168, 110, 100], upper2: [180, 255, 255]}
  # Road surface: dark, unsaturated. Too little of it near the robot means off the road.
  road: {lower: [0, 0, 15], upper: [180, 70, 120]}

morphology:
  kernel_px: 3            # square structuring element
  erode_iterations: 1     # removes speckle and anti-aliasing fringes
  dilate_iterations: 1    # restores the strips' width after erosion

yellow:
  min_area_px: 6          # smaller blobs are noise (at process_width)
  max_area_px: 2500       # bigger blobs are duckies or merged clutter, not dashes
  max_join_m: 0.33        # a segment between consecutive dash centres longer than this is dropped
  max_extent_m: 0.16      # a blob reaching farther than this along the ground stands up: a duckie

white:
  hough: {rho: 1, theta_deg: 1, threshold: 8, min_line_length: 6, max_line_gap: 3}
  side_probe_px: 2        # how far either side of an edge the mask is read to tell inner from outer
  max_angle_deg: 70       # ground direction beyond this from straight ahead cannot bound our lane

red:
  hough: {rho: 1, theta_deg: 1, threshold: 10, min_line_length: 10, max_line_gap: 4}
  max_angle_deg: 25       # near-horizontal in the image
  max_distance_m: 0.8     # a stop line farther than this is not reported
  min_lane_overlap_m: 0.05  # the line must cross this much of our own lane (not the opposite one)
  merge_m: 0.03           # red edges this close to the closest one are the same stop line
  # A stop line is paint: along its near edge the red above it is a strip's depth, even from
  # column to column. The lower edge of a red object standing on the road is not (detector._flat_strip).
  strip_m: 0.035          # the strip's width on the floor as the red mask sees it (sim frames: 0.033-0.037)
  depth_columns: 7        # columns sampled along the near edge
  min_depth_share: 0.7    # ... this share of them must have red at the edge
  min_depth_ratio: 0.5    # median depth within these multiples of the strip's depth there
  max_depth_ratio: 1.6
  max_depth_spread: 0.3   # depth range (one odd column dropped) at most this share of the median
  depth_slack_px: 2       # plus this many processing pixels in each test (blur, morphology)

lane:
  # Where the markings lie relative to the right-lane centre (+ left), measured on
  # the sim's road textures (tile 0.585 m, lane centre 0.2 tile off the tile centre).
  yellow_m: 0.117
  white_inner_m: -0.132
  white_outer_m: -0.174
  width_m: 0.249          # yellow centre to white inner edge
  far_white_shift_m: 0.54 # the far road edge's white line lies this far left of our own edge's offset
  # Curve tiles (road_shape.py), measured on the sim's tile textures and lane curves: radii from
  # the pivot corner of the lane centre, the yellow dash centres and the white lines.
  left_centre_radius_m: 0.428
  right_centre_radius_m: 0.183
  yellow_radius_m: 0.32
  outer_white_radius_m: [0.53, 0.66]  # taped in chamfered straight pieces: the radius varies
  inner_white_radius_m: [0.04, 0.07]  # a triangle in the corner

fit:
  max_point_distance_m: 0.5  # farther points are too coarse, and the road may bend there
  vote_e_m: 0.01          # histogram bin of the segment vote that starts the fit
  vote_phi_deg: 2.0
  yellow_weight: 1.5      # a dash centre stands for a whole dash; a white point for a third of an edge
  near_scale_m: 0.4       # weight 1 / (1 + (x / near_scale)^2): near points are sharper
  huber_m: 0.015          # residuals beyond this count linearly, not squared
  gate_m: 0.05            # points this far off the final fit are outliers (other lane's lines, cross streets)
  gates_m: [0.05, 0.05]   # successive inlier gates while refining each start
  # Curvatures (1/m) to start from; the fit keeps the start that explains most points.
  # Adding the sim's arcs (2.44, -5.68) made straights worse and curves no better: the
  # outer white line of a sim curve is chamfered straight pieces, not an arc (docs/lane.md).
  curvature_starts: [0.0]
  curvature_prior: 0.05   # pull towards a straight road, in metres of residual per 1/m of curvature
  max_curvature: 6.0      # 1/m; the sim's tightest lane bends at r = 0.175 m
  # With remembered points behind the robot (memory), the road behind gets a curvature of its own and
  # the fit starts from these (ahead, behind) pairs. Starting from the map's bends as well ([-5.46, 0],
  # [2.34, 0], [0, -5.46], [0, 2.34], [-5.46, -5.46], [2.34, 2.34]: right r 0.183 m, left 0.428 m) was
  # 0.3 deg better on curves (median, recorded drives) and cost 40 ms a frame instead of 10 under load.
  bend_starts: [[0, 0]]
  # With the memory, a frame whose fit explains no road (or under memory.min_yellow_explained of the dashes
  # seen now) may be fitted again from Duckietown's bends (arcs of known radius: lane.right_centre_radius_m,
  # left_centre_radius_m), each beginning or ending ahead of or behind the robot at one of change_m; the
  # curvatures stay, the pose and where the curvature changes are fitted. The single change above lies at
  # the robot: entering a sharp right bend that begins 10 cm ahead it explained neither the straight behind
  # nor the arc ahead, and the closed loop got no estimate ("wrong_way") on 18 % of curve frames. On six
  # closed-loop episodes' paths rendered again (docs/lane.md) curves with an estimate 65 -> 95 %, 8.2 -> 5.1 deg.
  # Off at first (ce752a8): given estimates on sharp bends, the planner's straight-road lane laws steered out
  # of them (ETH_small_intersect seeds 0 and 12). On since the planner takes the bend's curvature (its lane PID's
  # feed-forward) and completes a bend its trail began inside of (docs/lane.md).
  retry_starts:
    enabled: true
    change_m: [0.05, 0.15, 0.3]
    max_change_m: 0.5     # the camera sees half a metre ahead
    refine: 2             # starts that go on to the fit, of the best-explaining (4: no better, slower)
  min_points: 3           # fewer inlier points than this: no estimate
  # A white edge may be the far side of the road (lane.far_white_shift_m left of our own edge): on a sharp
  # right bend our own white line is a triangle in the corner and the camera sees only the far one. Taken
  # for our right edge it outvoted the yellow dashes: in the closed loop (realistic suite, seed 11) 34 % of
  # curve frames were "wrong_way" (no estimate) with the robot on the lane centre.
  far_white: true
  min_road_fraction: 0.3  # of the near ground that looks like road; less means off the road
  wrong_way_margin_m: 0.05  # yellow this far right of white means we face the other way
  wrong_way_range_m: 0.6  # only lines this close count for that test

memory:
  # Markings remembered from earlier frames, moved by our own motion (memory.py; the node hears the
  # planner's commands for it, as the DOLO tracker does): the fit then spans the robot, not only
  # what lies ahead of the camera. Without commands (no planner) the fit has each frame alone.
  enabled: true
  keyframe_m: 0.03        # a frame's points are remembered after this much driving since the last ones
  keep_m: 0.5             # forgotten after this much driving ...
  keep_s: 3.0             # ... or this long: dead reckoning drifts
  behind_m: 0.25          # remembered points farther behind the axle than this are not fitted
  cell_m: 0.03            # one remembered point per marking and cell (the newest)
  weight: 0.6             # a remembered point's weight in the fit, against one seen now
  min_yellow: 3           # with this many yellow dashes seen now (within fit.max_point_distance_m) ...
  min_yellow_explained: 0.3  # ... where the fit explains fewer of them, the frame is fitted alone
