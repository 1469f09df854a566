# The simulated Khepera I and the simulator's timing. SI units: metres, seconds, radians
# unless a key says otherwise (_deg). Loaded and validated by khepera_sim.config.

tick_period: 0.064          # [s] one control tick (the paper's 64 ms step)
physics_substeps: 4         # pymunk steps per tick (16 ms each: < 4 mm travel per step)
physics_iterations: 10      # pymunk solver iterations
collision_slop: 0.0003      # [m] allowed overlap (pymunk's default 0.1 would be 10 cm here)
# Fraction of an overlap left after 1 s (pymunk's collision_bias; default 0.9^60 = 0.0018).
# 0.5^60: half of an overlap is pushed out per 1/60 s, so a robot that keeps driving into a
# wall (velocity set once per tick) rests ~0.5 mm inside it instead of ~3 mm.
collision_bias: 8.7e-19
# Last resorts, never reached in a healthy run (a killed actuator is announced, not waited
# out); reaching one marks the trial degraded in its summary (docs/interfaces.md).
command_timeout: 30.0       # [wall s] no cmd_vel for a tick this long -> zero command + event
start_timeout: 120.0        # [wall s] longest wait without progress (no new ack or reader) before a trial starts
watchdog_period: 0.05       # [wall s] how often the node checks the two timeouts above

body:
  diameter: 0.055           # [m] Khepera I: 55-57 mm
  mass: 0.08                # [kg] 80 g

wheels:
  base: 0.053               # [m] distance between the wheels (52-53 mm)
  radius: 0.0075            # [m] for reference only: commands are wheel surface speeds
  max_speed: 0.2            # [m/s] per wheel; commands are clipped to +/- this
  noise_sd: 0.05            # proportional wheel noise: wheel *= 1 + N(0, noise_sd) per tick

# Six front IR proximity sensors, order left to right (as docs/interfaces.md). Each sits on
# the body rim at its angle and looks radially outwards along one ray.
ir:
  source: >-
    Exponential response curve value(d) = amplitude * exp(-(d - offset) / scale), clipped to
    [0, max_value], with proportional Gaussian noise, as given in /work/shared/DESIGN.md
    ("1100*exp(-(d-1 cm)/2.5 cm) with 3% proportional noise (Enki)"). Note: the Enki
    Khepera.cpp we could inspect builds its IR sensors with its own generic parameters
    (range 10 cm, 1200, -0.9, 7, 20), so this exact curve is the design's, not a verbatim
    Enki port. Range recovery inverts the curve; beyond max_range the reading is 0 and the
    range +inf (REP-117).
  angles_deg: [85, 45, 10, -10, -45, -85]
  max_range: 0.05           # [m] Khepera IR sees about 5 cm
  amplitude: 1100.0
  offset: 0.01              # [m]
  scale: 0.025              # [m]
  max_value: 1023.0         # 10-bit ADC saturation (reached at d <= 11.8 mm)
  noise_sd: 0.03            # proportional: value *= 1 + N(0, noise_sd)

# 1-D colour camera (the paper used a K6300, 160 x 120 pixels; we keep one row of 120).
# The field of view is 120 degrees, much WIDER than the K6300's: the position sense localises
# from one image (a sense keeps no state), which needs three known landmark points in view.
# Measured over 300 random poses (python test/test_localization.py 300 120): 90 deg / 60 px
# localises 17% of poses, 90 deg / 120 px 43%, 120 deg / 120 px 58% (position error p50 1.9 cm,
# p90 5 cm, heading p90 2.3 deg).
camera:
  pixels: 120
  fov_deg: 120.0
  noise_sd: 3.0             # Gaussian pixel noise [rgb8 units], per channel

# Paper 5.3: "At the start of each experiment the robot had an energy level of 1.0. Each
# 64 ms the energy level decreased by 0.02." That cannot be right: 1.0 / 0.02 = 50 ticks,
# so a robot would starve in 3.2 s, and even a robot fed to 2.0 would last 6.4 s - against
# the reported 1.5-3.6 feedings per 120 s, which need robots that survive tens of seconds
# between feedings. We use 0.0016 per tick = 0.025 per s, chosen from the reported
# behaviour: a random wanderer that starts at 1.0 and misses the feeder dies at 625 ticks
# = 40 s, well within a 120 s trial (the paper: "turning left invariably meant that the
# robot would not find the feeder before it ran out of energy"); a robot circling the
# arena along the walls (one loop ~40 s here) survives a loop from 1.0 and two from 2.0.
# The conflict experiment (paper 6.1) sets it to 0.0 through an override.
energy:
  initial: 1.0
  max: 2.0
  decay_per_tick: 0.0016

# Conflict domain (paper 6.1): while the two robots' centres are within `proximity`, each
# robot's injury grows every tick by rate * the other's strength; above threshold: dead.
# With rate 0.0016 a continuous fight against the strong robot (1.0) kills the weak one
# (0.6) in 625 ticks = 40 s, while the strong one takes 0.6 injury in that time (it would
# need 67 s of fighting to die): together with the time to the first encounter this gives
# the paper's ~60 s survival under uncritical fighting (paper 6.3: 63.4 +/- 25.0 s).
injury:
  proximity: 0.09           # [m] centre distance (body gap of 35 mm)
  rate: 0.0016
  threshold: 1.0

# ROS node details.
node:
  markers_every_ticks: 8    # robot/feeder markers every N ticks (static ones at each reset)
  warn_throttle: 1.0        # [wall s] rate limit of repeated warnings
  teleop_hold_ticks: 8      # a /<robot>/cmd_vel_teleop message drives this many ticks (0.5 s, as twist_mux)

# The built-in trivial wandering controller of scripts/sim.py (for checking the world only).
wander:
  speed: 0.12               # [m/s] forward
  turn_rate: 2.5            # [rad/s] turning away, in place
  obstacle_range: 0.03      # [m] a front IR range below this means "obstacle ahead"
