# Regular simulation of the paper (Shi & Qin 2016, section 5.1, Figure 5).
# Six UAVs start inside the valley at the entrance, in the zig-zag that Assumption 8 forces
# (UAV i at x = 0, -5, 0, -5, 0, -5, y evenly spaced from 23.5 down to -1.5), at v_min with heading 0.
# The paper reports min({d_ij/2} U {d_if}) = 1.13 > R_p, no collision and full coverage.
# Note: this valley breaks the paper's own Assumption 2 (its widest part needs n >= 11); `swarm check`
# says so, and the swarm covers it all the same.
type: valley-sweep-mission
version: 1
name: regular
description: Paper section 5.1, regular simulation (Figure 5)
valley:
  upper: "15*cos(0.04*x) + 12"          # f_1
  lower: "12.5*sin(0.03*x + 1.5) - 17.5" # f_n
law:
  coverage_radius: 7      # R_a
  sensing_radius: 7       # R_s
  safety_radius: 1        # R_p
  spacing: 5              # R_m
  repulsion_radius: 3.5   # r_m (not given in the paper; 3.45-3.6 work)
  period_s: 0.5           # T
  speed_min: 0.5          # v_min
  speed_max: 2.5          # v_max
  cruise_speed_x: 1.2     # v0x
  max_turn_rad: 0.7853981633974483  # dtheta_max = pi/4 (not given in the paper)
  sync_gain: 0            # l (any l > 0 makes UAVs 1 and n collide in the narrow part)
uavs:                     # UAV 1 (upper border) first
  - {x: 0,  y: 23.5, heading_rad: 0, speed: 0.5}
  - {x: -5, y: 18.5, heading_rad: 0, speed: 0.5}
  - {x: 0,  y: 13.5, heading_rad: 0, speed: 0.5}
  - {x: -5, y: 8.5,  heading_rad: 0, speed: 0.5}
  - {x: 0,  y: 3.5,  heading_rad: 0, speed: 0.5}
  - {x: -5, y: -1.5, heading_rad: 0, speed: 0.5}
duration_s: 250
coverage_from_x: 0
