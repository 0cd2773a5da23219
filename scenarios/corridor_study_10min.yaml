# corridor_study.yaml with its first 10 minutes of demand: the same corridor at a size for the
# SUMO side-by-side speed comparison (bench/sumo_compare.py; SUMO+simpla on the full hour takes hours).
name: corridor_study_10min
description: corridor_study.yaml with 10 minutes of demand, for the SUMO speed comparison.
seed: 1
duration_s: 2400
step_s: 0.1
corridor:
  links: 28
  link_length_m: 500
  lanes: 4
  on_ramps:
  - name: on1
    link: 1
    length_m: 250
    entry_speed_kmh: 60
  - name: on4
    link: 4
    length_m: 250
    entry_speed_kmh: 60
  - name: on21
    link: 21
    length_m: 150
    entry_speed_kmh: 60
  - name: on23
    link: 23
    length_m: 150
    entry_speed_kmh: 60
  off_ramps:
  - name: off25
    link: 25
  - name: off26
    link: 26
  - name: off24
    link: 24
road:
  free_speed_kmh: 100
  capacity_speed_kmh: 85
  saturation_flow_vphpl: 2480
  jam_density_vpkmpl: 180
demand:
  cav_share: 0.5
  arrivals: poisson
  until_s: 600
  od:
  - from: start
    to: end
    flow_vph: 8000
  - from: start
    to: off25
    flow_vph: 200
  - from: start
    to: off26
    flow_vph: 200
  - from: start
    to: off24
    flow_vph: 200
  - from: on1
    to: end
    flow_vph: 200
  - from: on4
    to: end
    flow_vph: 200
  - from: on21
    to: end
    flow_vph: 700
  - from: on21
    to: off25
    flow_vph: 100
  - from: on23
    to: end
    flow_vph: 900
  - from: on23
    to: off26
    flow_vph: 100
controller:
  time_gap_s: 0.6
  gain_per_s: 0.5
platooning:
  configuration: E
  catchup_speed_factor: 1.07
  catchup_max_s: 6.5
  join_range_m: 150
fuel:
  drag_reduction: false
