# The arena of the paper's section 5.1 / 6.1 (Figure III). REP-103: metres, radians,
# x east, y north, origin at the centre of the arena, yaw counter-clockwise from +x.
# Colours are rgb8 triples as the camera sees them (before shading and noise).
# The schema (and what the loader refuses) is described in docs/worlds.md.
arena:
  size: 1.5                 # square side [m], or [width, height] for a rectangle
  wall_thickness: 0.02      # [m]
  wall_colour: [150, 150, 150]
  # Per-wall brightness factors (a fixed light): make the corner of a landmark panel
  # visible as an intensity step in the image, which the position sense uses.
  shading: {north: 1.0, east: 0.85, south: 0.7, west: 0.8}

# One landmark per corner, a coloured panel running `extent` metres along both walls.
# A landmark is either a corner panel, {name, corner: [x, y] (an arena corner), extent,
# colour}, running `extent` metres along both walls that meet there, or a wall panel,
# {name, wall: north|east|south|west, at, extent, colour}, centred at `at` along that wall
# (the x coordinate on north/south, y on east/west) and `extent` metres long. Panels must
# lie on their walls and not overlap; colours must differ from each other and from walls,
# obstacles, feeder and robots (the vision tells objects apart by colour).
landmarks:
  - {name: north_east, corner: [0.75, 0.75], colour: [40, 70, 230], extent: 0.3}
  - {name: south_east, corner: [0.75, -0.75], colour: [230, 210, 30], extent: 0.3}
  - {name: south_west, corner: [-0.75, -0.75], colour: [200, 40, 200], extent: 0.3}
  - {name: north_west, corner: [-0.75, 0.75], colour: [230, 40, 40], extent: 0.3}

# The feeder of the north-west corner: a solid cylinder, full until a robot touches it,
# then empty for `refill_time` seconds.
feeder:
  position: [-0.58, 0.58]
  radius: 0.03
  colour_full: [30, 210, 60]
  colour_empty: [70, 90, 70]
  contact_distance: 0.01    # gap between robot body and feeder that counts as contact [m]
  # Empty for this long after a feeding. Measured with 20 trials per strategy (evaluate.py,
  # seeds 0-19): 20 s gives SE 3.00, AVFP 3.75, AGFP 4.80 feedings/120 s; 30 s gives 3.00,
  # 3.70, 3.50; 25 s with the low-energy threshold at 1.65 gives 3.00, 3.75, 3.85. That
  # threshold (foraging.yaml) is derived from this time: the general approach heads back
  # so as to arrive as the feeder refills.
  refill_time: 20.0         # [s]

# Two fixed box obstacles (centre, size, yaw), inside the arena and not overlapping.
obstacles:
  - {name: obstacle_east, centre: [0.25, 0.15], size: [0.16, 0.16], yaw: 0.0, colour: [235, 235, 235]}
  - {name: obstacle_west, centre: [-0.2, -0.25], size: [0.12, 0.2], yaw: 0.4, colour: [235, 235, 235]}

# Robots and their start poses. Each trial draws the actual start from the seed:
# position uniformly within +/- jitter_xy, yaw within +/- jitter_yaw of the given pose;
# every start so drawn must leave the robot's body clear of walls, obstacles, feeder and
# the other robot's starts (the loader refuses the file otherwise).
# A run uses the first N robots (the simulator's `robots` option; foraging: 1, conflict: 2).
# strength: the conflict domain's fixed strength (paper 6.1); khepera2 is the weak one.
robots:
  - {name: khepera1, pose: [0.35, -0.45, 1.5708], jitter_xy: 0.1, jitter_yaw: 3.1416, strength: 1.0, colour: [240, 140, 20]}
  - {name: khepera2, pose: [-0.45, 0.1, -1.5708], jitter_xy: 0.1, jitter_yaw: 3.1416, strength: 0.6, colour: [20, 200, 220]}
