# Too few UAVs for a very wide valley (Shi & Qin 2016, special case 2, Figure 10): 4 UAVs in a field
# 57-66 m wide, three times what they can line up across (Assumption 2: n > (W_1 - R_s)/R_m + 1 = 12.8,
# and 4 UAVs line up across less than 22 m). The field is closed all round: f_n = -30 + 3 sin(0.03 x) to
# the south, f_1 = 30 + 3 cos(0.025 x) to the north, walls at x = 0 and x = 200 (sampled every 4 m:
# tools/sample_borders.py; the west wall belongs to the upper border, the east wall to the lower one).
# The swarm builds two virtual borders one after the other (plan.virtual_borders.count: 2) and sweeps
# three lanes: east between f_n and V_1 = f_n + 20 (built from what UAV 4 senses, as in too_few.yaml),
# round V_1's tip at the east wall, west between V_1 and V_2 = f_n + 40, round V_2's tip at the west
# wall, and east again between V_2 and f_1. UAV 1 follows V_1 and then f_1, UAV 4 f_n and then V_2; in
# each lane that ends round a tip, the UAV that follows that tip's border (the inner one of the turn)
# trails the other by lag_m. The main heading changes automatically; the flight ends as the swarm
# reaches the east wall in the last lane.
type: valley-sweep-mission
version: 1
name: too_few_wide
description: Paper section 5.2, special case 2 for a very wide valley (4 UAVs, virtual borders f_n + 20, f_n + 40, Figure 10)
valley:
  x_range: [0, 200]
  # the west wall, then f_1
  upper: [[0, -30.000], [0, -27.968], [0, -25.935], [0, -23.903], [0, -21.871], [0, -19.839], [0, -17.806], [0, -15.774],
          [0, -13.742], [0, -11.710], [0, -9.677], [0, -7.645], [0, -5.613], [0, -3.581], [0, -1.548], [0,
          0.484], [0, 2.516], [0, 4.548], [0, 6.581], [0, 8.613], [0, 10.645], [0, 12.677], [0, 14.710], [0,
          16.742], [0, 18.774], [0, 20.806], [0, 22.839], [0, 24.871], [0, 26.903], [0, 28.935], [0, 30.968],
          [0, 33.000], [4, 32.985], [8, 32.940], [12, 32.866], [16, 32.763], [20, 32.633], [24, 32.476], [28,
          32.295], [32, 32.090], [36, 31.865], [40, 31.621], [44, 31.361], [48, 31.087], [52, 30.802], [56,
          30.510], [60, 30.212], [64, 29.912], [68, 29.613], [72, 29.318], [76, 29.030], [80, 28.752], [84,
          28.485], [88, 28.234], [92, 28.001], [96, 27.788], [100, 27.597], [104, 27.429], [108, 27.288], [112,
          27.173], [116, 27.087], [120, 27.030], [124, 27.003], [128, 27.005], [132, 27.038], [136, 27.100],
          [140, 27.191], [144, 27.310], [148, 27.456], [152, 27.627], [156, 27.822], [160, 28.039], [164,
          28.276], [168, 28.529], [172, 28.798], [176, 29.078], [180, 29.368], [184, 29.664], [188, 29.963],
          [192, 30.262], [196, 30.560], [200, 30.851]]
  # f_n, then the east wall
  lower: [[0, -30.000], [4, -29.641], [8, -29.287], [12, -28.943], [16, -28.615], [20, -28.306], [24, -28.022], [28,
          -27.766], [32, -27.542], [36, -27.354], [40, -27.204], [44, -27.094], [48, -27.026], [52, -27.000],
          [56, -27.018], [60, -27.078], [64, -27.181], [68, -27.324], [72, -27.506], [76, -27.723], [80,
          -27.974], [84, -28.253], [88, -28.558], [92, -28.883], [96, -29.224], [100, -29.577], [104, -29.935],
          [108, -30.295], [112, -30.650], [116, -30.996], [120, -31.328], [124, -31.640], [128, -31.929], [132,
          -32.190], [136, -32.420], [140, -32.615], [144, -32.772], [148, -32.889], [152, -32.965], [156,
          -32.998], [160, -32.988], [164, -32.936], [168, -32.840], [172, -32.704], [176, -32.530], [180,
          -32.318], [184, -32.074], [188, -31.799], [192, -31.499], [196, -31.177], [200, -30.838], [200,
          -28.782], [200, -26.726], [200, -24.669], [200, -22.613], [200, -20.557], [200, -18.500], [200,
          -16.444], [200, -14.388], [200, -12.331], [200, -10.275], [200, -8.219], [200, -6.163], [200, -4.106],
          [200, -2.050], [200, 0.006], [200, 2.063], [200, 4.119], [200, 6.175], [200, 8.232], [200, 10.288],
          [200, 12.344], [200, 14.401], [200, 16.457], [200, 18.513], [200, 20.569], [200, 22.626], [200,
          24.682], [200, 26.738], [200, 28.795], [200, 30.851]]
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
  sync_gain: 0.05         # l: holds the inner UAV's lag
plan:
  main_heading:
    mode: auto
  virtual_borders:
    offset_m: 20            # q: V_k = f_n + 20 k
    count: 2
    tip_setback_m: 12
    lag_m: 14
  border_guard_m: 1.5
uavs:                     # in the field's south-west corner, UAV 1 (by V_1) first
  - {x: 12, y: -12.44, speed: 0.5}
  - {x: 9, y: -16.78, speed: 0.5}
  - {x: 12, y: -21.11, speed: 0.5}
  - {x: 9, y: -25.44, speed: 0.5}
duration_s: 470
coverage_from_x: 0        # the whole field
