# Planner defaults. Override per run: --params FILE or --set group.name=value.
# Units: metres, seconds, radians, m/s, rad/s. Angles +left, as in shared/schema.py.
# Typed in services/planner/params.py: every key here has a field there, and the reverse.
# Not here, because another service must agree on them:
# - gap.target_m 0.45 and gap.band_m 0.10 (camera to the leader's rear marker, "in band" is target +/- band):
#   shared/contract.py FOLLOW_GAP, which the sim scores against; --set gap.target_m=... still overrides.
# - the camera's place ahead of the axle: CameraInfo.camera_forward_m, from the bus (the sim's camera).

trackers:
  policy: prefer=aruco,dolo   # or "fuse"; --policy on the command line sets this
  stale_s: 0.3                # a tracker silent this long (frame time) is not used
  hold_s: 0.5                 # the filtered leader outlives its last measurement this long
  fallback_s: 0.2             # prefer: the first tracker blind this long while a later one sees -> the later one
  min_confidence: 0.05        # found targets below this are ignored
  accel_sigma: 1.5            # filter process noise, distance (m/s^2)
  yaw_accel_sigma: 6.0        # filter process noise, bearing and yaw (rad/s^2)
  noise:                      # measurement noise per tracker name; unknown names get "default"
    default: {distance_m: 0.03, bearing_rad: 0.03, yaw_rad: 0.15}
    aruco: {distance_m: 0.02, bearing_rad: 0.02, yaw_rad: 0.10}
    dolo: {distance_m: 0.05, bearing_rad: 0.03, yaw_rad: 0.25}

watchdog:
  stale_s: 0.3                # no fresh lane (wall clock, in the node) or tracker (frame time) input -> STOPPED
  lane_lost_s: 0.5            # lane estimates invalid this long -> STOPPED (lane_lost)
  max_dt_s: 0.1               # a longer gap between frames is integrated as this (after a pause)

speed:
  cruise_mps: 0.20            # MOVING_IN_LANE: lane following without the leader in view
  max_mps: 0.45               # cap on any forward command
  approach_mps: 0.25          # cap while approaching a stop line
  approach_min_mps: 0.18      # ... and the least speed then, unless the gap is below the band
  turn_mps: 0.20              # cap inside the intersection ...
  # ... unless the leader is farther than the band (seen, or its last fix along its trail): it drove on
  # while we stood at our line (intersection.pause_s). At 0.20 the follower crossed 0.2-0.3 m behind the
  # band and caught up only on the road beyond (realistic suite: 15 % of the time above the band, all of
  # it in or just after intersections). Pure pursuit swung wide of a tight RIGHT (0.175 m radius) at
  # speed with the robot's lags (0.30: 4way seed 13 took a wrong turn), so it was held to 0.22 (LEFT 0.30)
  # until the path was pursued from the predicted pose (intersection.pursue_predicted): then 0.35 / 0.40.
  # Five of the realistic suite's worst episodes: 4way s13 48 -> 54 % in band, ETH_large_intersect s13
  # 62 -> 71 %, udem1 s13 68.5 -> 74 %, regress_4way_adam s13 57 %, robotarium2 s11 69 -> 68 %, every
  # turn agreed, no collision (runs/cruise1, with leader.reckon_out_of_view's cruise speed).
  catch_up_mps: {LEFT: 0.40, RIGHT: 0.35, STRAIGHT: 0.40}
  accel_mps2: 1.0             # rate limits on the forward command (stops are immediate)
  decel_mps2: 2.0

gap:
  kp: 1.2                     # (m/s) per metre of gap error
  rate_gain: 1.0              # weight of the closing rate (leader speed = own speed + gap rate)
  too_close_m: 0.25           # below: STOPPED (leader_too_close)
  resume_m: 0.32              # above: all clear again (hysteresis)
  too_close_fresh_s: 0.07     # only a measurement this recent (about 2 frames) can say "too close"
  # In a bend (the leader turned trail.bend_min_deg or more against us), hold the gap along the leader's
  # trail, with its speed over the ground from the trail (services/planner/trail.py gap_along,
  # leader_speed), not the straight line and our speed plus its rate. Round a bend the straight line is a
  # chord: it shrinks while both keep their speed, which reads as a gap too short and a leader braking.
  # The follower braked to a stop there, let the leader out of view round the bend and drove the rest of
  # it blind (loop_obstacles, loop_dyn_duckiebots). On a straight the two are the same, and the filter's
  # rate answers a braking leader sooner. "Too close" is always the straight line.
  along_trail_in_bends: true
  # At an intersection (a stop line in view within the last second) a leader turned trail.bend_min_deg or
  # more is crossing it: its straight-line gap closes as it turns, which reads as a leader braking. On,
  # FOLLOWING keeps rolling at speed.approach_min_mps then, as APPROACHING_INTERSECTION does, unless the
  # gap is below the band. DOLO sees the turning leader side on (ArUco loses its marker): the follower
  # braked to a stop short of its line and fell 10-15 cm behind the band through the turn after
  # (regress_4way_adam seed 0: 24 % of the episode above the band, against 1 % with ArUco). Off by
  # default: measured on (dolo6 at b14e984) it gave regress_4way_adam seed 1 88 % in band against 83 %
  # off, but seed 0 came up close behind the turning leader, whose yaw DOLO reads badly side on at that
  # range; the RIGHT was read as STRAIGHT and the follower left the road (2 of 6 turns; off: 6 of 6).
  roll_behind_turning_leader: false
  # A stopping envelope under the gap controller: never faster than (gap - standstill_m) / stop_time_s, so
  # that if the leader stopped dead now we would come to rest no nearer than standstill_m. stop_time_s is how
  # long we keep rolling after a command to stop: the robot's dead time and speed lag (robot.delay_s 0.15 +
  # tau_v_s 0.20) and a frame's margin. The controller's closing rate comes a few frames late (the filter): a
  # leader stopping for 2 s (the realistic suite) left the follower at 0.29-0.33 m, below the band's lower
  # edge (0.35); the suite was below the band 12 % of the time (8 % with the envelope and the changes beside
  # it, README). At the leader's 0.20 m/s the envelope asks for 0.45 m: the target.
  standstill_m: 0.37
  stop_time_s: 0.45

leader:
  unseen_s: 0.6               # FOLLOWING -> MOVING_IN_LANE after this long without the leader
  # Searching: out of view, the leader is looked for along the lane (and through the intersection with
  # the turn it was seen to take), for a bounded distance; then STOPPED (leader_lost). A stop meanwhile
  # (too close, say) drives none of it: on regress_4way_adam the DOLO follower, stopped by a false "too
  # close" as the leader turned out of view, stayed stopped for good with the leader's RIGHT in its queue.
  lost_s: 3.0                 # out of view this long: in the lane at search_mps from here on ...
  search_m: 1.5               # ... and STOPPED (leader_lost) once this far driven since it was last seen, or
                              # once the lane is lost meanwhile (watchdog.lane_lost_s): it keeps the lane
  search_mps: 0.15            # cruise is 0.20: the leader may have stopped out of view
  # A leader last seen standing (its speed along its trail below standing_mps) is still there until it is
  # seen to move: out of view for up to standing_hold_s we drive no nearer to its last fix, along its trail,
  # than the envelope's gap.standstill_m. ArUco loses a leader stopped side on in a bend (the marker faces
  # away): the follower stood 0.28 m behind it, lost it, drove on at cruise and stopped "too close" at 0.18 m
  # (realistic suite, udem1 seed 11). A leader lost while moving is not held to: the marker turns away in
  # every tight bend, and holding there lost the leader for good (measured, tests/test_planner_closed_loop.py).
  standing_mps: 0.05
  # Out of view in a manoeuvre, for speed.catch_up_mps (core.py _catching_up): a leader last seen moving
  # (standing_mps or more) is taken on at cruise_mps at least, not at its speed at the last fix (it is seen
  # last as it pulls away from its line, still slow); where its trail does not reach ahead of us (we are
  # turning off it), its gap is the last one measured less what we drove since. In regress_4way_adam seed 13
  # (realistic suite) the follower crossed most of its RIGHTs at turn_mps with the leader out of view, the
  # trail's last fix no longer ahead of it: 57 -> 64 % in band (runs/reckon1), every turn agreed.
  reckon_out_of_view: true
  standing_hold_s: 3.0

lane:
  kp: 12.0                    # (rad/s) per metre of look-ahead lateral error
  ki: 6.0
  kd: 0.1
  # y = d + lookahead*sin(heading) is what is steered to zero. 0.30, not 0.15: with the robot's response in
  # the loop (0.15 s dead time, 0.25 s yaw lag) k*L = 1.8 rad/s left an offset ringing (at 0.2 m/s it decayed
  # to 0.84 of itself in 6 s, and a right curve's entry error stayed at 9 cm; with 0.30: 1.6 cm and 2.2 cm
  # after 6 s; tests/test_planner_units.py). The heading loop k*L = 3.6 rad/s is still damped with the lag.
  lookahead_m: 0.30
  omega_max: 4.0
  i_limit: 2.0                # integral's share of omega, rad/s (a 0.175 m curve at 0.2 m/s needs 1.1)
  d_tau_s: 0.05               # low-pass on the derivative
  min_speed_mps: 0.02         # below this no steering (and no integration)
  # Above this speed kp and ki fall as 1/v and lookahead_m grows as v (services/planner/control.py), so the
  # loop behaves as at this speed: with fixed gains it was unstable from about 0.22 m/s (approaching a line at
  # 0.25, catching up at 0.45: robotarium2 seed 11 weaved from +19 to -41 to +52 deg on its approach).
  schedule_mps: 0.20
  # A lane estimate's curvature (the lane fit from the map's bends; the default fit's is pulled towards a
  # straight road) turns us by this times v*k at once, instead of the integral building it up as we drift
  # off the bend; 0: off. The curvature past a change ahead is taken once we are within curvature_lead_s
  # of it: the robot's dead time and yaw lag (robot.delay_s 0.15 + tau_w_s 0.25).
  curvature_feedforward: 1.0
  curvature_lead_s: 0.4

intersection:
  approach_m: 0.60            # stop line (axle to line) within this -> APPROACHING_INTERSECTION
  min_sightings: 3            # frames a stop line must be seen before it counts (one false alarm is not a line)
  trigger_m: 0.05             # axle this far before the line -> start the manoeuvre
  visible_m: 0.22             # the camera sees a stop line until the axle is this close to it ...
  unseen_m: 0.12              # ... so one not seen again over this much driving, while farther, is dropped
  entry_offset_m: 0.0         # from the stop line to the start of the Bézier (the tile edge)
  entry_from_leader: true     # the path's entry pose from where the leader crossed the line (else the lane estimate)
  tile_m: 0.585
  lane_offset_m: 0.117        # right-lane centre to the yellow centre line (0.20 tile)
  run_out_m: 0.15             # straight stretch after the curve for pure pursuit to aim at
  finish_m: 0.02              # path done this close to its end
  cooldown_m: 0.30            # stop lines are ignored this far after a manoeuvre (the far side's lines)
  lookahead_m: {LEFT: 0.15, RIGHT: 0.10, STRAIGHT: 0.20}
  # Pure pursuit on the intersection path from where we will be once the commands in flight have acted
  # (robot.delay_s ahead, as the trail's pursuit is), not from where we are: with the robot's dead time in
  # the loop the follower swung wide of a tight RIGHT at speed (tests/planner_scenario.py: 3-7 cm off,
  # 2-4 cm predicted; at 0.30 m/s one of three RIGHTs was lost without it).
  pursue_predicted: true
  # At the line (WAITING_AT_STOP_LINE): stand pause_s at rest, from when our speed (odometry's model of it) is
  # below rest_mps (Duckietown's traffic code: "full stop at the stop line is mandatory", no duration given;
  # 0 keeps the published benchmark figures, made without a stop), and with nothing queued wait up to wait_s
  # for the leader's manoeuvre to show (it is beyond the line, or it comes back into view) rather than guess.
  pause_s: 0.0
  rest_mps: 0.02
  wait_s: 3.0
  default_action: STRAIGHT    # after wait_s with no evidence at all: this (a guess, logged and counted)
  max_path_time_s: 8.0        # a manoeuvre that takes longer than this ends (odometry has drifted)

road:
  # The roads' grid in the odometry frame (road.RoadGrid): an intersection path is laid along it.
  use_grid: true              # false: along our heading minus the lane estimate's heading at the line
  # A Kalman filter on the grid's angle (road.RoadGrid): a good estimate's road direction has this 1-sigma
  # error; the odometry's heading drifts by drift_per_rad of what we turn and drift_deg_per_sqrt_m with
  # distance; an estimate beyond gate_sigmas is not along the grid (a curve's road). Measured offline on
  # the dolo6 and paper6 recordings: grid error median 1.7 -> 1.0 deg, p95 15-22 -> 5-6 deg.
  heading_sigma_deg: 4.0
  drift_per_rad: 0.05
  drift_deg_per_sqrt_m: 1.0
  gate_sigmas: 3.0
  start_sigma_deg: 5.0        # the grid at the start (0: along our first heading), 1 sigma
  min_confidence: 0.6         # lane estimates folded in: status ok, this confident ...
  max_heading_rad: 0.35       # ... heading error below this ...
                              # ... while we drive straight (driving: bends are not along the grid) ...
  min_stop_line_m: 0.35       # ... and no stop line this close (a cross street's lines skew the estimate)
  memory_m: 0.5               # the lane centre from an estimate this recent places the path's entry
  approach_on_grid: true      # APPROACHING_INTERSECTION steers on that lane centre along the grid road, from
                              # when we drive straight (driving.straight_max_radps) to the line: entered in a bend
                              # (a false stop line in a curve, loop_obstacles s11), the trail or the lane steers

manoeuvre:
  turn_deg: 40.0              # leader heading change past the line that means LEFT/RIGHT
  straight_deg: 20.0          # ... within this and far enough past the line: STRAIGHT
  lost_turn_deg: 20.0         # leader vanished mid-manoeuvre: looser threshold
  straight_m: 0.25
  window: 5                   # samples the median is taken over
  min_samples: 3
  history_s: 3.0
  lost_s: 0.3
  edge_bearing_deg: 20.0      # last bearing beyond this when it vanished: it went that way

node:
  sync_wait_s: 0.05           # wait this long (wall) for alive trackers to answer the lane's frame
  # ... and this long when CameraInfo says the source is in lockstep (the sim waits for our Command, up
  # to its command_timeout_s of 1 s): a loaded machine then gives the same episode as an idle one.
  lockstep_sync_wait_s: 0.5
  state_hz: 1.0               # PlannerState is published on change and at this rate

# robot: the robot's response to a command, for dead reckoning (delay_s, tau_v_s, tau_w_s), is
# filled in from shared/contract.py's FOLLOWER_RESPONSE, which the DOLO tracker's ego-motion uses
# too (override with --set robot.delay_s=...).

driving:
  # Our last yaw rate at most this: we drive straight on, not round a bend. Only then does the road grid
  # take lane estimates (road), the lane guard take over from the trail (trail.lane_guard_m), the trail's
  # bend get measured from our own heading (trail.extend_after_s).
  straight_max_radps: 0.5

trail:
  enabled: true               # steer along the leader's trail where it reaches far enough ahead
  lookahead_m: 0.25           # pure-pursuit look-ahead on the trail (from the axle, after the dead time)
  spacing_m: 0.01             # trail points closer than this to the last one are not kept
  max_age_s: 8.0              # older points are not trusted (dead reckoning drifts)
  extend_after_s: 0.1         # leader unseen this long part-way round a bend: finish the bend for it
  bend_min_deg: 20.0          # heading change along the trail that means "in a bend"
  bend_run_out_m: 0.3         # straight after the completed bend
  # The leader seen again after its bend was completed for it: where the guess passes this close to the new
  # fix, the guess up to there is kept to steer round (else all of it goes, and pure pursuit cuts across
  # from our last fixes before the bend to the new one beyond it). A fix seen again after a bend is often
  # 0.1-0.2 m off the guess: DOLO places a robot cut by the image's side 6-14 cm off, and the guess starts
  # from such fixes. At 0.10 pure pursuit cut across a right bend at catch-up speed towards a robot in
  # the oncoming lane taken for the leader (0.14 m off the guess), 0.1 m into that lane, and met it
  # (realistic, loop_dyn_duckiebots seed 12); at 0.20 it kept round the bend, no collision (runs/bridge20:
  # six episodes, udem1 s12's 0.4 s off the road gone too, in band within 0.6 points but that one).
  bridge_m: 0.20
  # The trail steers inside the lane; a good lane estimate keeps us in it. Where one (status ok, this
  # confident) puts the look-ahead point (lane.lookahead_m ahead, as the lane PID steers it at or below
  # lane.schedule_mps) this far off the lane centre, the lane PID steers instead, until it is back within
  # lane_release_m. After a turn our
  # odometry's heading has drifted and the trail ahead, measured during it, with it: following it at catch-up
  # speed the follower drove straight on 14 deg off the lane, the estimate saying so, and over the lane's
  # line (realistic suite, robotarium2 and regress_4way_adam seed 11).
  lane_guard_m: 0.06
  lane_release_m: 0.03
  # Engaged by an estimate this confident, held (opt-in) by one down to lane_guard_hold_confidence: confidence flickers
  # across one threshold from frame to frame (udem1 seed 12: 0.72, 0.59, 0.63, 0.66, 0.70, 0.53), and at 0.6 to
  # hold as well the trail and the PID took turns at the wheel and the follower left the road. Not 0.5 to
  # engage: in the realistic suite at ed200f8 (frames turning <= straight_max_radps, the look-ahead off by
  # lane_guard_m or more) curve estimates of 0.5-0.6 that said so had us near the centre 43 % of the time
  # (265 of 622; >= 0.6: 27 %, 147 of 554), and on ETH_small_intersect seed 11 one such (3 cm left, 23 deg
  # left, truth on the centre line) engaged the guard, which steered hard right and off the road.
  # The hold is off by default (0.6, the engage threshold): on the whole realistic suite at 8666fea the hold at 0.4
  # was no better (80.3 % in band against 80.8 % without, 4 episodes better, 8 worse), and with it
  # loop_dyn_duckiebots s11 took a path where DOLO's oncoming-robot lock (docs/dolo_tracker.md) hit twice, while
  # udem1 s12, which it was for, left the road for 1.2 s; at 0.6 both are back to 0 collisions and 0.4 s
  # (runs/hold06).
  lane_guard_confidence: 0.6
  lane_guard_hold_confidence: 0.6
  # ... while we drive straight only (driving.straight_max_radps): in a bend (the trail round it) the lane's
  # direction turns under us and the straight look-ahead error misreads it. With estimates on sharp bends
  # (lane fit.retry_starts) the guard steered left in a right bend and off the road (ETH_small_intersect s12).

obstacles:
  # Stop for an object in our lane ahead (services/planner/obstacle_watch.py), from the detectors'
  # sightings (tracker.objects: DOLO). The leader is never an obstacle here: the gap keeps it away.
  # Opt-in: on loop_obstacles the DOLO follower stopped for good beside a duckie that the route keeps
  # 0.13 m clear of (DOLO placed it 5 cm from the leader's trail): a duckie's position from the
  # detector is not yet good enough to run this in every episode. --set obstacles.enabled=true.
  enabled: false
  labels: [duckie]            # the detector classes that stop us (other duckiebots are traffic, not obstacles)
  stop_m: 0.40                # camera to the object's centre, ahead; the robot still rolls ~0.1 m after the stop
  half_width_m: 0.10          # this close to the arc we drive (our curvature) is our corridor: half our body
                              # (0.065) plus a duckie's half width
  # Other duckiebots, on by default: one that is not the leader, this close ahead (its centre: about
  # gap.too_close_m to its rear) and this close to our path, stops us as the leader would. On
  # loop_dyn_duckiebots the DOLO follower drove into the leader, which DOLO saw dead ahead but had not
  # kept as the leader. Narrower than a duckie's corridor: a parked robot the route passes 0.13 m off.
  robots: true
  robot_stop_m: 0.35
  robot_half_width_m: 0.07
  min_frames: 3               # seen in this many fresh frames before it stops us (one frame is a false alarm)
  stale_s: 0.25               # sightings older than this (frame time) are not used: about 7 frames at 30 Hz
  clear_s: 1.0                # not seen in the frames of this long: all clear (frames must keep coming)
