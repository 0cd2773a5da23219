# A small freeway corridor: 3 km of 3 lanes (six 500 m links, the paper's average link), one
# on-ramp and one off-ramp, 50 % CAVs under the paper's configuration E (platooning on the two
# leftmost lanes, at most 22 per platoon, platoons per link). Demand flows for 250 s; the run lasts
# long enough for everyone to leave. Loaded by platoon.scenario.load.
name: corridor_small
description: Three-lane corridor with an on-ramp and an off-ramp, configuration E, 50 % CAVs.
seed: 1
duration_s: 400
step_s: 0.1
corridor:
  links: 6                   # or link_lengths_m: [500, 500, ...]
  link_length_m: 500
  lanes: 3                   # lane 0 is the rightmost
  on_ramps:                  # an acceleration lane right of lane 0 from the link's start
    - {name: on1, link: 1, length_m: 250, entry_speed_kmh: 60}
  off_ramps:                 # a diverge at the link's end, from lane 0
    - {name: off3, link: 3}
road:                        # per lane, as in the single-lane scenarios (no length_m here)
  free_speed_kmh: 100
  capacity_speed_kmh: 85
  saturation_flow_vphpl: 2480
  jam_density_vpkmpl: 180
demand:
  cav_share: 0.5             # market penetration
  arrivals: poisson          # per OD pair
  until_s: 250
  od:                        # veh/h per origin-destination pair ("start", ramps; ramps, "end")
    - {from: start, to: end, flow_vph: 3000}
    - {from: start, to: off3, flow_vph: 400}
    - {from: on1, to: end, flow_vph: 400}
    - {from: on1, to: off3, flow_vph: 100}
controller:
  time_gap_s: 0.6
  gain_per_s: 0.5
platooning:
  configuration: E           # none, A-E (paper Table 2); or lanes/max_size/per_link:
  # lanes: leftmost_2        # none, all, leftmost_1, leftmost_2
  # max_size: 22             # or unlimited
  # per_link: true           # platoons break at link ends
  catchup_speed_factor: 1.07
  catchup_max_s: 6.5
  join_range_m: 150
fuel:
  drag_reduction: false
lane_change:                 # MOBIL (Kesting, Treiber & Helbing 2007) and the project's safety
  politeness: 0.25
  threshold_mps2: 0.2
  bias_right_mps2: 0.2
  safe_decel_mps2: 4.0
  min_gap_m: 2.0
  min_interval_s: 3.0
  exit_lookahead_m_per_lane: 300
