# The quick profile of the paper's studies (platoon study table3|table4 --quick):
# corridor_study.yaml cut down so that a whole study runs in well under a minute on 2 cores. Three
# km of 3 lanes (six 500 m links), an on-ramp whose merge is the bottleneck and an off-ramp;
# demand for 150 s, the run long enough for everyone to leave. The numbers are a smoke test of the
# pipeline, not the paper's regime.
name: corridor_quick
description: Quick profile of the configuration and penetration studies (3 km, 3 lanes, 150 s of demand).
seed: 1
duration_s: 300
step_s: 0.1
corridor:
  links: 6
  link_length_m: 500
  lanes: 3
  on_ramps:
    - {name: on2, link: 2, length_m: 250, entry_speed_kmh: 60}
  off_ramps:
    - {name: off3, link: 3}
road:
  free_speed_kmh: 100
  capacity_speed_kmh: 85
  saturation_flow_vphpl: 2480
  jam_density_vpkmpl: 180
demand:
  cav_share: 0.5             # Table 3's market penetration; Table 4 sweeps it
  arrivals: poisson
  until_s: 150
  od:
    - {from: start, to: end, flow_vph: 4200}
    - {from: start, to: off3, flow_vph: 500}
    - {from: on2, to: end, flow_vph: 900}
    - {from: on2, to: off3, flow_vph: 200}
controller:
  time_gap_s: 0.6
  gain_per_s: 0.5
platooning:
  configuration: E           # the studies set the configuration per case
  catchup_speed_factor: 1.07
  catchup_max_s: 6.5
  join_range_m: 150
fuel:
  drag_reduction: false      # the studies run with and without
