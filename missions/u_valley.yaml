# U-shaped valley of the paper (Shi & Qin 2016, special case 1 of section 5.2, Figures 7-8), with the
# main heading changed at marked positions (the paper's validation: "each black arrow represents a new
# main heading direction which takes effect when the UAVs are at marked positions nearby").
# The valley runs east, turns by 180 degrees round a hill and runs back west. Its borders are sampled
# points (Remark 13) and have sharp corners: a pointed hill tip, two acute pockets at the far corners of
# the outer border and a narrow trap in its floor, which the swarm cannot enter (the paper leaves "the
# tips of the sharp concave parts" uncovered); the way back widens to 42 m, more than 6 UAVs can line up
# across (Assumption 2 fails there, as for the paper's "last part which is too wide").
# UAV 1 follows the hill (upper border), UAV 6 the outer border (lower border). The law runs in the frame
# of the main heading; each new heading takes effect when a UAV crosses the line through its mark
# perpendicular to the heading before it, and the frame turns to it by at most slew_deg per period.
# The extreme UAVs are x-synchronised (sync_gain 0.02): without it the inner UAV, which has the shorter
# way round the hill, runs far ahead of the outer one. The border guard (plan.border_guard_m) keeps the
# middle UAVs from cutting the hill's corners where the chain bends round them.
# Coverage is measured on the valley polygon east of x = 0 (both legs), after the whole swarm is back
# west of x = 0. The same valley with the automatic heading mode: u_valley_auto.yaml.
type: valley-sweep-mission
version: 1
name: u_valley
description: Paper section 5.2, special case 1 (U-shaped valley, Figure 8), scheduled main headings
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
    mode: schedule
    schedule:               # the paper's black arrows
      - {at: [110, 0], heading_deg: 45}    # nearing the hill's tip
      - {at: [128, 8], heading_deg: 90}    # rounding it
      - {at: [140, 35], heading_deg: 135}  # past the hill
      - {at: [125, 50], heading_deg: 180}  # on the way back
    slew_deg: 5.625         # the frame turns by at most this per period (<= dtheta_max)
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
