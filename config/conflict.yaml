# Parameters of the conflict resolution tree (paper section 6, Figure VII). The layers
# below these are the foraging controller's, with the parameters of config/foraging.yaml.
# Times in seconds, speeds in m/s, angles in radians, distances in metres.

uncritical_fighting:
  # Attack speed (the approach-object competence's forward speed). Slower than the
  # foraging layers' cruising speed (0.12): an attacker closes in carefully, so a robot
  # that yields and drives away can break contact; a robot that fights back cannot.
  speed: 0.10

weak_sense:
  # The opponent counts as stronger when the injury it inflicts in one tick exceeds what
  # an opponent of one's own strength would inflict by this fraction.
  margin: 0.05

pecking_order_adherence:
  speed: 0.14                 # speed when avoiding a remembered stronger opponent

stylized_hierarchy_formation:
  # The display: remain motionless for seconds_per_strength * own strength after first
  # seeing an unknown robot (strong 1.0 -> 6 s, weak 0.6 -> 3.6 s).
  seconds_per_strength: 6.0
  # The opponent is displaying once it has stayed still this long (in our image, while we
  # stand still); moving after that = it ended its display first (it is the weaker).
  min_display: 1.0
  # "Still" within the image noise (60 px over 90 deg: 1 px = 0.026 rad): bearing change
  # below bearing_tolerance and apparent width change below width_tolerance * width +
  # width_slack (radians).
  bearing_tolerance: 0.06
  width_tolerance: 0.25
  width_slack: 0.03
  forget_after: 3.0           # an opponent that did not display is forgotten after this long out of view
