# Default scenario: 2 km of one lane; 80 s of arrivals at 1,800 veh/h (30 vehicles with seed 1, 19
# of them CAVs, each CAV a node in its own process); a slowdown at 60 s sends a wave back through the
# platoons, which break and form again; everyone has left the road by the end.
name: default
description: Mixed single-lane traffic at 50 % CAV penetration with one slowdown.
seed: 1
duration_s: 200
step_s: 0.1
road:
  length_m: 2000
  free_speed_kmh: 100
  capacity_speed_kmh: 85
  saturation_flow_vphpl: 2480
  jam_density_vpkmpl: 180
demand:
  flow_vph: 1800
  cav_share: 0.5
  arrivals: poisson
  until_s: 80
controller:
  time_gap_s: 0.6
  gain_per_s: 0.5
platooning:
  max_size: 22
  catchup_speed_factor: 1.07
  catchup_max_s: 6.5
  join_range_m: 150
  follower_steady_state: controller
fuel:
  drag_reduction: false
incidents:
  - {start_s: 60, duration_s: 15, speed_kmh: 20, position_m: 1200}
