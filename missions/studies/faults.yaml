# A subset of the fault study's rows (tools/faults.py, docs/faults.md "The fault study") as a study: each row a case,
# flown end to end over MAVLink (engine: run), five seeds each. The rows that need the wall clock (run.speedup) fly
# after one another as every run does; a full sweep takes about an hour on a quiet 2-core machine.
type: valley-sweep-study
version: 1
name: faults
description: the regular mission under some of the fault study's rows, swarm run, five seeds
mission: ../regular.yaml
engine: run
seeds: {from: 1, count: 5}
cases:
  - {name: none}
  - {name: wind gusts 0.3 m/s, set: {faults.wind.sigma_m_s: 0.3}}
  - {name: GPS noise 0.5 m, set: {faults.gps.sigma_m: 0.5}}
  - {name: velocity loop fitted to ArduPilot, set: {vehicle.velocity_loop: arducopter}}
  - {name: MAVLink loss 10 %, set: {faults.mavlink.loss: 0.1}}
  - {name: peer loss 30 % in 2 s bursts, set: {faults.peer.loss: 0.3, faults.peer.burst_s: 2}}
  - {name: controller 3 killed at t = 100 s, set: {run.kill_controller: "3@100"}}
  - {name: autopilot link of UAV 3 cut for 5 s at t = 100 s, set: {run.cut_link: "3@100+5"}}
  - {name: wall clock 5x, set: {run.speedup: 5}}
  - {name: "wall clock 5x, both cores busy", set: {run.speedup: 5, run.busy_cores: 2}}
  - name: MAVLink delay 0.25 s + 0.05 s jitter, wall clock 5x
    set: {run.speedup: 5, faults.mavlink.delay_s: 0.25, faults.mavlink.jitter_s: 0.05}
figures: [min_separation, collisions, coverage, wall_time_s]
