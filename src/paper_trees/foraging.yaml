# Parameters of the foraging and mapping tree (paper section 5, Figure IV).
# Speeds in m/s, angles in radians, distances in metres, energy in the simulator's units
# (1.0 at the start of a trial, 2.0 after feeding).

move:
  speed: 0.12                 # forward speed of the move competence

avoid_obstacles:
  near: 0.03                  # an IR range below this is an obstacle
  turn_rate: 2.5              # turn-away angular speed
  # The two outermost sensors (+-85 deg) look sideways: a wall alongside is no obstacle
  # unless it is closer than this.
  side_near: 0.012

approach_full_feeders:
  speed: 0.12
  max_distance: 1.0           # ignore a feeder estimated farther than this

touch_full_feeders:
  distance: 0.12              # a full feeder estimated closer than this is touched
  max_bearing: 0.5            # ... when it is roughly ahead
  speed: 0.08

approach_object:              # the shared approach-object competence
  gain: 2.5                   # angular speed per radian of bearing
  max_turn: 2.5

turn_toward:                  # the shared turn-toward-location competence
  gain: 3.0
  max_turn: 2.5
  search_turn: 1.5            # turn rate while the position is unknown
  speed: 0.1                  # creep-on speed once facing the location
  recall: 5.0                 # [s] without a fix, go on dead-reckoning from the last fix this long
  give_way: 4.0               # [s] after an obstacle, the general approach detours straight on

structured_exploration:
  # The pre-defined landmark sequence: a square along the arena boundary, clockwise,
  # i.e. a right turn at every corner (paper Figure V, dashed arrow).
  sequence: [north_west, north_east, south_east, south_west]
  speed: 0.12
  reach_distance: 0.38        # a corner counts as reached when the robot is this close
  reach_width: 1.2            # ... or, without a position fix, when its panel spans this angle
  search_bearing: -1.2        # target not visible: turn right, as at a corner
  # [s] after an obstacle, search turning the way the avoidance turned (a full turn takes
  # 2.5 s at max_turn): right after a feeding the avoidance often turns the robot left,
  # away from the feeder, and a right-turning search took it back, the two alternating
  # for 10-20 s beside the feeder (trace: seed 10 of the visible-position approach).
  follow_avoidance: 3.0

low_energy:
  # Fires below this energy: 10 s after a feeding (2.0 - 10 s x 0.025/s), so that a robot
  # turning back at once (~1.2 m at 0.12 m/s from where it then is) arrives as the feeder
  # refills (refill_time 20 s, world.yaml). With 1.65 (14 s) it arrived 7-10 s after the
  # refill, no sooner than the visible approach's shortcut (AVFP 3.75, AGFP 3.80 per 120 s,
  # seeds 0-19); 1.70 gives AGFP 4.85, 1.75 4.80 (AVFP 3.75 with all three).
  threshold: 1.75

approach_visible_feeder_position:
  speed: 0.12
  visible_margin: 0.0         # the remembered position must lie this far inside the field of view
  arrived: 0.15               # closer than this to the position counts as seeing it
  # Without a position fix, a remembered position within this of a landmark's corner is in
  # view where that landmark is (the feeder is 0.24 m from the north-west corner). Only ~60%
  # of poses give a fix, and with the fix alone the drive lost control every few ticks on
  # the way back, the exploration steering the robot to the next corner in between.
  landmark_radius: 0.35
