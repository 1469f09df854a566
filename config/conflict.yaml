# Parameters of the conflict resolution tree (paper section 6, Figure VII). The layers
# below these are the foraging controller's, with the parameters of config/foraging.yaml.
# Times in seconds, speeds in m/s, angles in radians, distances in metres.

uncritical_fighting:
  speed: 0.14                 # attack speed (the approach-object competence's forward speed)

weak_sense:
  # The opponent counts as stronger when the injury it inflicts in one tick exceeds what
  # an opponent of one's own strength would inflict by this fraction.
  margin: 0.05

pecking_order_adherence:
  speed: 0.14                 # speed when avoiding a remembered stronger opponent

stylized_hierarchy_formation:
  seconds_per_strength: 12.0  # the display lasts this long per unit of strength
  bearing_tolerance: 0.08     # the opponent moved (ended its display) when its bearing ...
  distance_tolerance: 0.04    # ... or estimated distance changed more than this
