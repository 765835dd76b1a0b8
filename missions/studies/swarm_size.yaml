# Swarm size against valley width: the regular mission with its lower border lowered by w - 17.5 m (w = 17.5 is the
# regular valley), and 4 to 10 UAVs generated across the entrance in the paper's zigzag. How many UAVs does a valley
# of this width need to be covered without a collision?
type: valley-sweep-study
version: 1
name: swarm-size
description: 4 to 10 UAVs in the regular valley widened by 0 to 7.5 m, three jittered seeds each
mission: ../regular.yaml
engine: sim
seeds: [1, 2, 3]
jitter_m: 0.3
set:
  valley.params.w: 17.5
  valley.lower: "12.5*sin(0.03*x + 1.5) - w"
  uavs: {count: 6, layout: zigzag}
grid:
  valley.params.w: [17.5, 20, 22.5, 25]
  uavs.count: [4, 6, 8, 10]
figures: [min_separation, collisions, coverage, overlap_ratio]
