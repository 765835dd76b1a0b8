# U-shaped valley of the paper (Shi & Qin 2016, special case 1 of section 5.2, Figures 7-8), with the
# main heading changed automatically: no schedule. UAVs 1 and n read the way the valley runs off the
# border each follows (the border lies 90 degrees to the left of UAV 1's way, to the right of UAV n's,
# at its nearest point); when one of them has read a turn of more than 40 degrees from the main heading
# for 4 periods in a row, it proposes the turned heading as a new epoch in its peer messages, and every
# UAV adopts the highest epoch it hears (the same epoch from two proposers: the lower UAV number). A UAV
# may not turn the swarm back the other way within 160 periods of a change (in a U-turn the outer UAV
# still reads the last leg while the inner one has rounded the hill).
# Valley, law and start: as u_valley.yaml (see there).
type: valley-sweep-mission
version: 1
name: u_valley_auto
description: Paper section 5.2, special case 1 (U-shaped valley, Figure 8), automatic main headings
valley:
  # The hill: its south face going east, the pointed tip, its north face going west.
  upper: [[-90, 14], [-10, 14], [20, 12], [45, 15], [80, 16], [110, 13], [118, 14], [126, 22], [118, 30],
          [90, 33], [60, 30], [30, 31], [0, 30], [-10, 30], [-90, 30]]
  # The outer border: the floor going east (a 1.5 m wide, 11.5 m deep trap at x = 63), an acute pocket,
  # the far wall going north, another acute pocket, the ceiling going west, widening to the exit.
  lower: [[-90, -16], [-10, -16], [20, -18], [50, -14], [62, -13.5], [63.5, -25], [65, -13.2], [90, -12],
          [125, -17], [158, -26], [152, -8], [151, 40], [163, 70], [130, 62], [100, 60], [70, 64], [40, 62],
          [10, 66], [0, 70], [-10, 72], [-90, 72]]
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
  sync_gain: 0.02         # l: the extreme UAVs keep level with each other round the turn
plan:
  main_heading:
    mode: auto              # UAVs 1 and n read the valley's way off their borders; a turn of more than
    slew_deg: 5.625         # 40 degrees for 4 periods makes them propose a new heading to every UAV
  border_guard_m: 1.5       # obstacle avoidance at corners: no step ends within 1.5 m of a border
uavs:                     # UAV 1 (the hill's side) first; the zig-zag of the regular mission
  - {x: 0,  y: 10.5, speed: 0.5}
  - {x: -5, y: 5.9,  speed: 0.5}
  - {x: 0,  y: 1.3,  speed: 0.5}
  - {x: -5, y: -3.3, speed: 0.5}
  - {x: 0,  y: -7.9, speed: 0.5}
  - {x: -5, y: -12.5, speed: 0.5}
duration_s: 280
coverage_from_x: 0
