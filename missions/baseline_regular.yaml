# The baseline the paper argues against, on the paper's regular valley (section 5.1): the fixed-
# formation parallel-line sweep of the straight-corridor methods it cites ([20, 36, 37]: "lining up the
# robots and making them move in parallel lines between the borders"). Six UAVs line up across the
# entrance, one in the middle of each sixth of its 32 m width (lanes 5.3 m apart, well within 2 R_a), and
# fly straight along +x at v0x = 1.2 m/s in their lanes; they sense nothing and avoid nothing.
# Where the valley narrows (to 4.1 m at x = 228) the lanes run into the hills: collisions; where it
# widens (to 53 m) the formation cannot reach the borders: gaps. Compare with missions/regular.yaml, the
# same valley swept by the paper's law: tools/compare_baseline.py prints both side by side.
type: valley-sweep-mission
version: 1
name: baseline_regular
description: Fixed-formation parallel-line sweep (the straight-corridor baseline) on the regular valley
valley:
  upper: "15*cos(0.04*x) + 12"          # f_1
  lower: "12.5*sin(0.03*x + 1.5) - 17.5" # f_n
law:                      # as missions/regular.yaml (the baseline uses R_a, R_s, R_p, T and v0x only)
  coverage_radius: 7      # R_a
  sensing_radius: 7       # R_s
  safety_radius: 1        # R_p
  spacing: 5              # R_m
  repulsion_radius: 3.5   # r_m
  period_s: 0.5           # T
  speed_min: 0.5          # v_min
  speed_max: 2.5          # v_max
  cruise_speed_x: 1.2     # v0x
  max_turn_rad: 0.7853981633974483
  sync_gain: 0
baseline:
  formation: parallel_lines
  speed: 1.2              # the formation's speed along +x (the regular mission's v0x)
uavs:                     # the lanes, UAV 1 (the top one) first, all at the entrance
  - {x: 0, y: 24.33, speed: 1.2}
  - {x: 0, y: 18.99, speed: 1.2}
  - {x: 0, y: 13.65, speed: 1.2}
  - {x: 0, y: 8.32,  speed: 1.2}
  - {x: 0, y: 2.98,  speed: 1.2}
  - {x: 0, y: -2.36, speed: 1.2}
duration_s: 250
coverage_from_x: 0
