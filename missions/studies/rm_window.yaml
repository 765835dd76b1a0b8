# The r_m window of the regular mission (its comment says 3.45-3.6 work), mapped over seeds with a jittered start.
type: valley-sweep-study
version: 1
name: rm-window
description: the regular mission's r_m window, 3.3 to 3.7, five seeds of a 0.5 m, 0.05 rad start jitter each
mission: ../regular.yaml      # relative to the study file
engine: sim
seeds: {from: 1, count: 5}
jitter_m: 0.5
jitter_rad: 0.05
grid:
  law.repulsion_radius: [3.3, 3.4, 3.45, 3.5, 3.55, 3.6, 3.7]
