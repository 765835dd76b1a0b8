# Extreme simulation of the paper (Shi & Qin 2016, section 5.1, Figure 6).
# The UAVs start far outside the valley (above f_1, left of x = 0) at v_max with heading pi/2 (straight
# away from the valley), and v_max = 5 breaks Assumption 10; Assumptions 7 and 8 are broken too.
# The extreme UAVs sense their own border without a range limit (sensing.extreme_border_range), or
# UAV 1 never finds it. The paper: crashes only near the entrance (x in [0, 100]), full coverage
# for x >= 200, paths settled after x = 700.
type: valley-sweep-mission
version: 1
name: extreme
description: Paper section 5.1, extreme simulation (Figure 6)
valley:
  upper: "15*cos(0.04*x) + 12"          # f_1
  lower: "12.5*sin(0.03*x + 1.5) - 17.5" # f_n
law:
  coverage_radius: 7      # R_a
  sensing_radius: 7       # R_s
  safety_radius: 1        # R_p
  spacing: 5              # R_m
  repulsion_radius: 3.5   # r_m
  period_s: 0.5           # T
  speed_min: 0.5          # v_min
  speed_max: 5            # v_max, twice the regular one
  cruise_speed_x: 1.2     # v0x
  max_turn_rad: 0.7853981633974483  # dtheta_max = pi/4
  sync_gain: 0            # l
sensing:
  extreme_border_range: unlimited
uavs:                     # a diagonal line above the valley's entrance, UAV 1 lowest
  - {x: -20, y: 40, heading_rad: 1.5707963267948966, speed: 5}
  - {x: -23, y: 43, heading_rad: 1.5707963267948966, speed: 5}
  - {x: -26, y: 46, heading_rad: 1.5707963267948966, speed: 5}
  - {x: -29, y: 49, heading_rad: 1.5707963267948966, speed: 5}
  - {x: -32, y: 52, heading_rad: 1.5707963267948966, speed: 5}
  - {x: -35, y: 55, heading_rad: 1.5707963267948966, speed: 5}
duration_s: 800
coverage_from_x: 200
