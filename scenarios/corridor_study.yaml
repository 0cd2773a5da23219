# The corridor of the paper's studies (platoon study table3|table4): a stand-in
# for the downtown Los Angeles freeways (paper p. 6 and 10). 14 km of 4 lanes in 28 links of 500 m
# (the paper's average link), one hour of OD demand; the run lasts until everyone has left.
# Calibrated so that without platooning the freeway itself congests at merge bottlenecks, as the
# paper's network does (its no-platooning means: 986 s travel time, 520 s delay, 0.86 l/veh):
# - two light on-ramps near the start (on1, on4) and two heavy ones downstream (on21, on23, with
#   short 150 m acceleration lanes) where 9.0 k veh/h of mainline demand meets 1.8 k veh/h of ramp
#   demand; lane-0 vehicles yield to the merging ones (cooperative merging, Hidas 2005, see
#   CorridorSimulation._yield_to_mergers), so the merges are zipper-like, the ramps' own
#   (vertical) queues stay short and the queue grows on the main lanes, upstream of on21, to
#   about km 1 by the end of the hour (at about 35 km/h);
# - three off-ramps downstream of the bottlenecks; most trips run the whole corridor.
# Figures without platooning (the no-platooning runs of `platoon study table3`, runs.csv; the
# same from bench/corridor_calibration.py scenarios/corridor_study.yaml --seeds 1 2 3; means per
# vehicle; with the throttle level a(0.6), vehicle.throttle):
#   seed  travel_s  delay_s  delay/travel  fuel_l  trip_km  entry_wait_s  wall_s
#      1     780.5    346.1      44.3 %     0.961    12.07     138.7       128
#      2     786.1    352.1      44.8 %     0.952    12.06     159.5       123
#      3     756.2    321.2      42.5 %     0.960    12.09     144.3       134
#   (at full throttle, a(1.0): 745 s, 311 s, 0.94 l, 31 s of entry wait; before cooperative
#   merging, with absolute main-lane priority at merges: 525 s, 67 s = 13 %, 0.855 l, 12.7 km,
#   433 s of entry wait on the ramps)
# Short of the paper: travel time ~21 % below 986 s (delay ~44 % rather than 53 % of it) and fuel
# ~11 % above 0.86 l: with more demand the queue reaches the corridor start within the hour and
# turns into entry wait, which is booked apart (entry_wait_s: the wait at the origin before the
# vehicle is on the road, not part of travel time or delay, as the paper's measures are of
# vehicles on its network; runs.csv reports it).
name: corridor_study
description: 14 km, 4 lanes, 4 on-ramps, 3 off-ramps, one hour of demand, congested merges (the paper's studies).
seed: 1
duration_s: 7200             # the demand hour and one to clear the queues (runs stop once all have left)
step_s: 0.1
corridor:
  links: 28
  link_length_m: 500
  lanes: 4
  on_ramps:
    - {name: on1, link: 1, length_m: 250, entry_speed_kmh: 60}
    - {name: on4, link: 4, length_m: 250, entry_speed_kmh: 60}
    - {name: on21, link: 21, length_m: 150, entry_speed_kmh: 60}
    - {name: on23, link: 23, length_m: 150, entry_speed_kmh: 60}
  off_ramps:
    - {name: off25, link: 25}
    - {name: off26, link: 26}
    - {name: off24, link: 24}
road:
  free_speed_kmh: 100
  capacity_speed_kmh: 85
  saturation_flow_vphpl: 2480
  jam_density_vpkmpl: 180
demand:
  cav_share: 0.5             # Table 3's market penetration; Table 4 sweeps it
  arrivals: poisson
  until_s: 3600              # one hour of demand, as the paper's (144,000 trips over 1 h)
  od:
    - {from: start, to: end, flow_vph: 8000}
    - {from: start, to: off25, flow_vph: 200}
    - {from: start, to: off26, flow_vph: 200}
    - {from: start, to: off24, flow_vph: 200}
    - {from: on1, to: end, flow_vph: 200}
    - {from: on4, to: end, flow_vph: 200}
    - {from: on21, to: end, flow_vph: 700}
    - {from: on21, to: off25, flow_vph: 100}
    - {from: on23, to: end, flow_vph: 900}
    - {from: on23, to: off26, flow_vph: 100}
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
