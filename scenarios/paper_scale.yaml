# One of the corridors of the paper-scale run (bench/paper_scale.py runs 8 of them side by side,
# seeds 1-8: 120 km of 5-lane freeway, about 144,000 trips in the hour, as the paper's network
# of about 123 km of downtown Los Angeles freeways carried 144,000 trips in one hour, p. 6).
# A corridor of the study's kind (500 m links, on-ramps with acceleration lanes, off-ramps,
# configuration E at 50 % MPR) but 15 km of 5 lanes with a ramp pair every 2 km, so that trips
# are short (about 8 km) and 18,000 of them an hour fit: the busiest section carries about
# 10,000 veh/h against 12,400 veh/h of capacity (5 x 2,480), and each on-ramp 1,500 veh/h.
# It is a scale test (wall time, memory, no collision), not a calibration to the paper's network.
name: paper_scale
description: 15 km, 5 lanes, 7 on-ramps, 7 off-ramps, 18,000 trips in one hour (a paper-scale run's corridor).
seed: 1
duration_s: 7200             # the demand hour and one to clear (runs stop once all have left)
step_s: 0.1
corridor:
  links: 30
  link_length_m: 500
  lanes: 5
  on_ramps:
    - {name: on1, link: 1, length_m: 250, entry_speed_kmh: 60}
    - {name: on5, link: 5, length_m: 250, entry_speed_kmh: 60}
    - {name: on9, link: 9, length_m: 250, entry_speed_kmh: 60}
    - {name: on13, link: 13, length_m: 250, entry_speed_kmh: 60}
    - {name: on17, link: 17, length_m: 250, entry_speed_kmh: 60}
    - {name: on21, link: 21, length_m: 250, entry_speed_kmh: 60}
    - {name: on25, link: 25, length_m: 250, entry_speed_kmh: 60}
  off_ramps:
    - {name: off4, link: 4}
    - {name: off8, link: 8}
    - {name: off12, link: 12}
    - {name: off16, link: 16}
    - {name: off20, link: 20}
    - {name: off24, link: 24}
    - {name: off28, link: 28}
road:
  free_speed_kmh: 100
  capacity_speed_kmh: 85
  saturation_flow_vphpl: 2480
  jam_density_vpkmpl: 180
demand:
  cav_share: 0.5
  arrivals: poisson
  until_s: 3600
  od:
    - {from: start, to: end, flow_vph: 4000}
    - {from: start, to: off4, flow_vph: 500}
    - {from: start, to: off8, flow_vph: 1000}
    - {from: start, to: off12, flow_vph: 1000}
    - {from: start, to: off16, flow_vph: 1000}
    - {from: on1, to: off12, flow_vph: 1000}
    - {from: on1, to: end, flow_vph: 500}
    - {from: on5, to: off16, flow_vph: 1000}
    - {from: on5, to: off20, flow_vph: 500}
    - {from: on9, to: off20, flow_vph: 1000}
    - {from: on9, to: end, flow_vph: 500}
    - {from: on13, to: off24, flow_vph: 1000}
    - {from: on13, to: off28, flow_vph: 500}
    - {from: on17, to: off28, flow_vph: 1000}
    - {from: on17, to: end, flow_vph: 500}
    - {from: on21, to: end, flow_vph: 1500}
    - {from: on25, to: end, flow_vph: 1000}
    - {from: on25, to: off28, flow_vph: 500}
controller:
  time_gap_s: 0.6
  gain_per_s: 0.5
platooning:
  configuration: E
fuel:
  drag_reduction: false
