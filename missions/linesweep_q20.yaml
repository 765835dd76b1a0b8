# Line-sweep comparison (Shi & Qin 2016, section 5.3, Figure 12(b)): six UAVs sweep along the line f_n = -8 with
# the virtual border f_n + q, q = 20 (the total sweep range), as the paper compares itself with the
# line-sweep algorithm of its reference [20] (Figure 11). R_s = R_a = 2, R_p = 0.4, v0x = 0.2,
# v_max = 0.4, v_min = 0; R_m = 4 is implied by the paper's "W_1 < 22" (Assumption 2 with n = 6).
# Start: the paper sets the initial positions "according to Figure 11 except that the overlapped UAVs are
# separated"; that figure is not available, so the UAVs start in a close zig-zag column 1.1 m apart
# (more than 2 R_p), heading straight at the line at v0x, UAV 6 nearest to it. They fly straight on until
# UAV 6 first senses the line (d_nf <= R_s, plan.law_start), then the law starts, and UAV 1 follows the
# virtual border f_n + 20 that every UAV builds from the points of the line UAV 6 senses and sends.
# The paper leaves r_m open: 1.4 = 3.5 R_p, the ratio of the regular simulation (there r_m = 3.5 = 3.5
# R_p = R_s / 2; here R_s / 2 = 1.0 would start the repulsion only 0.2 m before two UAVs collide).
# There is no border on the far side; the valley's upper border is put out of reach at y = 40, and
# coverage is measured on the sweep range [f_n, f_n + q] (coverage_of: sweep_range).
# tools/compare_linesweep.py prints where the final deployment is reached and the overlap ratio, beside
# the paper's figures.
type: valley-sweep-mission
version: 1
name: linesweep_q20
description: Paper section 5.3, sweep along the line f_n = -8 with the virtual border f_n + 20 (Figure 12)
valley:
  upper: "40"             # nothing on this side within reach
  lower: "-8"             # the line to sweep along
law:
  coverage_radius: 2      # R_a
  sensing_radius: 2       # R_s
  safety_radius: 0.4      # R_p
  spacing: 4              # R_m
  repulsion_radius: 1.4   # r_m
  period_s: 0.5           # T
  speed_min: 0            # v_min
  speed_max: 0.4          # v_max
  cruise_speed_x: 0.2     # v0x
  max_turn_rad: 0.7853981633974483  # dtheta_max = pi/4
  sync_gain: 0            # l
plan:
  law_start: lower_senses_border
  virtual_borders:
    offset_m: 20            # q, the total sweep range
    count: 1
uavs:                     # UAV 1 (the virtual border's) first; heading straight at the line
  - {x: 0, y: 0,    heading_rad: -1.5707963267948966, speed: 0.2}
  - {x: 1, y: -0.5, heading_rad: -1.5707963267948966, speed: 0.2}
  - {x: 0, y: -1,   heading_rad: -1.5707963267948966, speed: 0.2}
  - {x: 1, y: -1.5, heading_rad: -1.5707963267948966, speed: 0.2}
  - {x: 0, y: -2,   heading_rad: -1.5707963267948966, speed: 0.2}
  - {x: 1, y: -2.5, heading_rad: -1.5707963267948966, speed: 0.2}
duration_s: 300
coverage_of: sweep_range
coverage_from_x: 0
