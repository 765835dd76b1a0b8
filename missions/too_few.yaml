# Too few UAVs (Shi & Qin 2016, special case 2 of section 5.2, Figure 9): 4 UAVs in a valley that needs 6.
# The valley is 27-31 m wide (f_n = -15 + 2 sin(0.03 x), f_1 = 14 + 2 cos(0.025 x), sampled every 4 m as
# the paper's Remark 13 has it: tools/sample_borders.py) and ends in a wall at x = 200; with R_s = 7 and
# R_m = 5, Assumption 2 needs n > 5.8 (`swarm check` says it fails for n = 4).
# UAV 4 (n) follows the lower border f_n; UAV 1 follows the virtual border f_n + q, q = 15, which every UAV
# builds from the points of f_n that UAV 4 senses and sends over the network (straight on ahead of UAV
# 4's last point, which is all that is known there). At the wall the valley turns: the main heading
# changes automatically (as in u_valley_auto.yaml), the virtual border is closed with its tip 10 m short
# of UAV 4's last point on f_n, and the swarm turns round the tip and sweeps the other side, UAV 1
# along the virtual border and UAV 4 along the far wall and then f_1, back to the entrance.
# So that the turn has room, UAV 1 trails UAV 4 by lag_m = 12 m on the way out: the extreme UAVs' x-
# synchronisation of eq. (14) (sync_gain 0.05) holds UAV 1 at UAV 4's x less the lag.
# Coverage is measured on the whole valley east of x = 0, after the swarm is back west of it.
type: valley-sweep-mission
version: 1
name: too_few
description: Paper section 5.2, special case 2 (4 UAVs, one virtual border f_n + 15, Figure 9)
valley:
  x_range: [0, 200]        # where `swarm check` examines the widths
  upper: [[-60, 14.141], [-56, 14.340], [-52, 14.535], [-48, 14.725], [-44, 14.907], [-40, 15.081], [-36, 15.243], [-32,
          15.393], [-28, 15.530], [-24, 15.651], [-20, 15.755], [-16, 15.842], [-12, 15.911], [-8, 15.960], [-4,
          15.990], [0, 16.000], [4, 15.990], [8, 15.960], [12, 15.911], [16, 15.842], [20, 15.755], [24,
          15.651], [28, 15.530], [32, 15.393], [36, 15.243], [40, 15.081], [44, 14.907], [48, 14.725], [52,
          14.535], [56, 14.340], [60, 14.141], [64, 13.942], [68, 13.742], [72, 13.546], [76, 13.353], [80,
          13.168], [84, 12.990], [88, 12.823], [92, 12.667], [96, 12.525], [100, 12.398], [104, 12.286], [108,
          12.192], [112, 12.116], [116, 12.058], [120, 12.020], [124, 12.002], [128, 12.003], [132, 12.025],
          [136, 12.066], [140, 12.127], [144, 12.206], [148, 12.304], [152, 12.418], [156, 12.548], [160,
          12.693], [164, 12.850], [168, 13.019], [172, 13.198], [176, 13.385], [180, 13.578], [184, 13.776],
          [188, 13.975], [192, 14.175], [196, 14.373], [200, 14.567]]
  # f_n, then the end wall up to f_1 (UAV 4 follows both)
  lower: [[-60, -16.948], [-56, -16.988], [-52, -17.000], [-48, -16.983], [-44, -16.937], [-40, -16.864], [-36, -16.764],
          [-32, -16.638], [-28, -16.489], [-24, -16.319], [-20, -16.129], [-16, -15.924], [-12, -15.705], [-8,
          -15.475], [-4, -15.239], [0, -15.000], [4, -14.761], [8, -14.525], [12, -14.295], [16, -14.076], [20,
          -13.871], [24, -13.681], [28, -13.511], [32, -13.362], [36, -13.236], [40, -13.136], [44, -13.063],
          [48, -13.017], [52, -13.000], [56, -13.012], [60, -13.052], [64, -13.121], [68, -13.216], [72,
          -13.337], [76, -13.482], [80, -13.649], [84, -13.835], [88, -14.038], [92, -14.255], [96, -14.483],
          [100, -14.718], [104, -14.957], [108, -15.196], [112, -15.433], [116, -15.664], [120, -15.885], [124,
          -16.093], [128, -16.286], [132, -16.460], [136, -16.613], [140, -16.743], [144, -16.848], [148,
          -16.926], [152, -16.977], [156, -16.999], [160, -16.992], [164, -16.957], [168, -16.894], [172,
          -16.803], [176, -16.686], [180, -16.546], [184, -16.382], [188, -16.199], [192, -15.999], [196,
          -15.785], [200, -15.559], [200, -13.550], [200, -11.542], [200, -9.534], [200, -7.525], [200, -5.517],
          [200, -3.508], [200, -1.500], [200, 0.508], [200, 2.517], [200, 4.525], [200, 6.534], [200, 8.542],
          [200, 10.551], [200, 12.559], [200, 14.567]]
law:
  coverage_radius: 7      # R_a
  sensing_radius: 7       # R_s
  safety_radius: 1        # R_p
  spacing: 5              # R_m
  repulsion_radius: 3.5   # r_m
  period_s: 0.5           # T
  speed_min: 0.5          # v_min
  speed_max: 2.5          # v_max
  cruise_speed_x: 1.2     # v0x
  max_turn_rad: 0.7853981633974483  # dtheta_max = pi/4
  sync_gain: 0.05         # l: holds UAV 1's lag behind UAV 4 (a lane has no narrow part)
plan:
  main_heading:
    mode: auto
  virtual_borders:
    offset_m: 15            # q: f_n + 15
    count: 1
    tip_setback_m: 10       # the tip, short of UAV 4's last point on f_n
    lag_m: 12               # UAV 1 trails UAV 4 by this on the way out
  border_guard_m: 1.5
uavs:                     # UAV 1 (by the virtual border) first
  - {x: 0,  y: -3.5,  speed: 0.5}
  - {x: -4, y: -6.17, speed: 0.5}
  - {x: 0,  y: -8.83, speed: 0.5}
  - {x: -4, y: -11.5, speed: 0.5}
duration_s: 340
coverage_from_x: 0
