# The r_m window of the regular mission (its comment says 3.45-3.6 work), mapped over seeds: each seed moves every
# UAV's start by up to 0.5 m and turns it by up to 0.05 rad, so that a seed means something in a faultless study.
type: valley-sweep-study
version: 1
name: rm-window
description: the regular mission's r_m from 3.3 to 3.8, ten jittered starts each, in the in-process engine
mission: ../regular.yaml      # relative to the study file
engine: sim
seeds: {from: 1, count: 10}
jitter_m: 0.5
jitter_rad: 0.05
grid:
  law.repulsion_radius: [3.3, 3.35, 3.4, 3.45, 3.5, 3.55, 3.6, 3.65, 3.7, 3.75, 3.8]
figures: [min_separation, collisions, coverage, overlap_ratio]
