# Parameters of the foraging and mapping tree (paper section 5, Figure IV).
# Speeds in m/s, angles in radians, distances in metres, energy in the simulator's units
# (1.0 at the start of a trial, 2.0 after feeding). Robot: khepera_sim/defaults/khepera.yaml.
#
# No value here encodes a world's layout. Parameters that depend on the arena are derived
# from the world file the run is given (its landmark map and arena size; never the
# feeder's position) and from the robot file, by paper_trees.foraging.derive_params; they
# are listed as comments below. A value written here wins over the derived one.
# docs/parameters.md gives every parameter, its meaning and where its value comes from.

move:
  speed: 0.12                 # forward speed: 60% of the wheels' max_speed (0.2), leaves room to steer

avoid_obstacles:
  near: 0.03                  # an IR range below this is an obstacle (IR max_range 0.05)
  turn_rate: 2.5              # turn-away angular speed
  # The two outermost sensors (+-85 deg) look sideways: a wall alongside is no obstacle
  # unless it is closer than this.
  side_near: 0.012

approach_full_feeders:
  speed: 0.12
  # derived: max_distance - ignore a feeder estimated farther than where it spans 4 camera
  #   pixels (feeder radius, camera fov_deg / pixels): 0.86 m with the Khepera camera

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
  # derived: sequence - the pre-defined landmark sequence along the arena boundary: the
  #   world's landmarks clockwise by angle around the arena centre, i.e. a right turn at
  #   every landmark (paper Figure V, dashed arrow). A list of landmark names here replaces it.
  # derived: reach_distance - a landmark counts as reached when the robot's fix is this
  #   close to its reference point: a quarter of the arena's shorter side (0.375 in 1.5 m);
  #   a fix this close to the walls places the robot on the lap, and the exploration then
  #   resumes from the landmark it has passed last (ExplorationMemory, docs/parameters.md)
  # derived: follow_avoidance - [s] after an obstacle, search turning the way the
  #   avoidance turned: a full turn at approach_object.max_turn plus the time to move one
  #   body diameter at `speed` (2.97 s). Right after a feeding the avoidance often turns the
  #   robot away from the feeder, and a search turning back alternated with it on the spot.
  speed: 0.12
  reach_width: 1.2            # ... or, without a position fix, when its panel spans this angle
  search_bearing: -1.2        # target not visible: turn right, as at a corner (clockwise sequence)

# derived: low_energy.threshold - fires once the robot, at its cruising speed (the fastest
#   forward speed of the layers), can have left the range at which it recognises the
#   feeder (approach_full_feeders.max_distance) since a feeding, from the robot's energy
#   model (decay_per_tick / tick_period): 1.82 in every arena (0.86 m at 0.12 m/s, 7.2 s).
#   The feeder's refill time is a world property the strategy does not read.

feeder_position_memory:
  recall: 5.0                 # [s] a feeding without a fix imprints the feeder sighted (with a fix) at most this long before
  # derived: settle - [s] before any position is remembered, a feeding placed by neither (no
  #   fix at the feeder nor on the way to it) is placed by the first fix this soon after the
  #   contact: the robot, at its cruising speed (the fastest forward speed of the layers,
  #   0.12), is still within approach_visible_feeder_position.arrived of where it fed
  #   (0.15 / 0.12 = 1.25 s). Later such feedings leave the position remembered.

approach_visible_feeder_position:
  speed: 0.12
  visible_margin: 0.0         # the remembered position must lie this far inside the field of view
  arrived: 0.15               # closer than this to the position counts as seeing it
  recall: 3.0                 # [s] without a fix, the position is seen relative to the landmarks of the last fix this long
  # derived: landmark_radius - which landmarks define the remembered position's location
  #   (paper 5.2: a location is defined in terms of the visible landmarks): within this of a
  #   landmark's reference point, that landmark (without a fix the position is then in view
  #   where that landmark is); farther from every landmark but this close to the walls, the
  #   two landmarks between which it lies along the boundary; in the interior none. The
  #   position is in view when a landmark that defines it is, or its bearing is in the field
  #   of view. The exploration's reach_distance (the same "at a landmark", "on the lap").
  # derived: skirt - [s] after each obstacle, the approach skirts it: for this long no turn
  #   back toward the side the avoidance turned away from (straight on instead), unless the
  #   robot may be within `arrived` of the position (there the obstacle is the feeder or its
  #   wall). Each contact starts it again: round the obstacle a body length at a time.
  #   Turning straight back, the approach and the avoidance alternated on the spot in front
  #   of a box between robot and position. One body diameter at `speed` (0.46 s).
