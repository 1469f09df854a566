# The viability experiments of the paper (sections 5.3 and 6.3).
foraging:
  trials: 20          # trials per strategy
  duration: 120.0     # simulated seconds per trial: feedings are counted over the first 120 s
conflict:
  trials: 20
  duration: 240.0     # maximum trial length; a weak robot alive at the end is censored
