# Parameters of examples/feeder_keeping.py (one section per layer or schema; the foraging
# tree's own file, src/paper_trees/foraging.yaml, is read first).

feeder_sense:
  max_distance: 1.0           # ignore a feeder estimated farther than this [m]

keep_near_feeder:
  standoff: 0.2               # watch the feeder from this far [m] (its distance estimate)
  band: 0.1                   # out of view, a position fix within standoff + band is close enough
  speed: 0.1                  # [m/s], also the fastest backing off
  gain: 1.0                   # speed per metre off the standoff
  search_bearing: 1.2         # nothing in view: turn on the spot (approach_object's bearing)

anticipate_refill:
  lead: 3.0                   # [s] start pressing against the feeder this long before the refill is due
  reach: 0.4                  # only a feeder seen closer than this [m]
  speed: 0.06
