# Parameters of the conflict resolution tree (paper section 6, Figure VII). The layers
# below these are the foraging controller's, with the parameters of paper_trees/foraging.yaml.
# Times in seconds, speeds in m/s, angles in radians, distances in metres.

uncritical_fighting:
  # Attack speed (the approach-object competence's forward speed): the foraging layers'
  # cruising speed. A pursuer cannot gain on a robot driving straight away from it, only
  # where that robot turns (walls, corners: the paper's "cornering"); two robots that both
  # attack push against each other and stay in contact until one dies. (Measured: 0.14
  # pins a yielding robot for good - reactive yielding = uncritical fighting; 0.10 lets
  # a robot that is attacked from behind outrun the attacker - uncritical fighting
  # survival > 120 s.)
  speed: 0.12

weak_sense:
  # Cumulative assessment (conflict.WeakSense): a robot being hurt stops fighting once its
  # injury exceeds tolerance x its own strength x the injury at which it dies (`life`,
  # derived from its own body, khepera.yaml injury.threshold; the injury rate is never
  # read). The strong robot has taken weak/strong strength x life when the weak one dies,
  # so tolerance x strong strength must exceed that (world file: 0.6/1.0 = 0.6), or the
  # strong robot too yields; the closer above it, the earlier the weak robot yields
  # (0.65: strength 0.6 yields at injury 0.39, 1.0 would at 0.65).
  tolerance: 0.65

# Pecking order adherence has no parameters: it only inhibits the fight drive while the
# weak memory holds (the foraging layers below avoid the opponent as an obstacle).

stylized_hierarchy_formation:
  # The display: remain motionless for seconds_per_strength * own strength after first
  # seeing an unknown robot (strong 1.0 -> 6 s, weak 0.6 -> 3.6 s).
  seconds_per_strength: 6.0
  # The opponent is displaying once it has stayed still this long (in our image, while we
  # stand still); moving after that = it ended its display first (it is the weaker).
  min_display: 1.0
  # "Still" within the image noise (120 px over 120 deg: 1 px = 0.017 rad): bearing change
  # below bearing_tolerance and apparent width change below width_tolerance * width +
  # width_slack (radians).
  bearing_tolerance: 0.06
  width_tolerance: 0.25
  width_slack: 0.03
  forget_after: 3.0           # an opponent that did not display is forgotten after this long out of view
