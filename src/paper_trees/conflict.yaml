# Parameters of the conflict resolution tree (paper section 6, Figure VII). The layers
# below these are the foraging controller's, with the parameters of paper_trees/foraging.yaml.
# Times in seconds, speeds in m/s, angles in radians, distances in metres.

uncritical_fighting:
  # Attack speed (the approach-object competence's forward speed): a little below the
  # foraging layers' cruising speed (0.12). Yielding is only an inhibition of fighting
  # (paper 6.2): the weak robot gets away by the foraging layers' default behaviour, which
  # is possible only if an attacker is slower than a cruising robot; at equal speed a
  # pursuer stays in contact with a robot driving straight away from it. The pursuer still
  # gains where the other turns (walls, corners: the paper's "cornering"), and two robots
  # that both attack push against each other until one dies. Measured (3 trials per
  # strategy, world_s100_000 of `worlds.py --seed 100`): at 0.12 a weak robot that yielded
  # stayed in contact until it died (seed 0: reactive yielding died at the same tick as
  # uncritical fighting); at 0.11 reactive yielding lived 154-227 s against 51-98 s and
  # pecking order adherence reached the trial's end (240 s), leaving nothing to improve.
  # Earlier: 0.14 pins a yielding robot for good; 0.10 lets a robot attacked from behind
  # outrun the attacker (uncritical fighting > 120 s).
  speed: 0.115

weak_sense:
  # Assessment within a fight (conflict.WeakSense): a robot being hurt stops fighting once
  # the injury taken in this fight exceeds tolerance x its own strength x the injury at
  # which it dies (`life`, derived from its own body, khepera.yaml injury.threshold; the
  # injury rate is never read). The strong robot has taken at most weak/strong strength x
  # life when the weak one dies, so tolerance x strong strength must exceed that (world
  # file: 0.6/1.0 = 0.6), or the strong robot too yields; the closer above it, the
  # earlier the weak robot yields (0.65: strength 0.6 yields after 0.39 in a fight, 1.0
  # would after 0.65).
  tolerance: 0.65

fight_memory:
  # A fight ends once the robot has been unhurt this long [s] (contact flickers where the
  # centres are about injury.proximity apart); the next contact is a new fight.
  pause: 1.0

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
