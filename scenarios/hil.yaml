# Hardware-in-the-loop style check: CAVs close behind each other (a platoon forms), then the
# front vehicle brakes to a stop as hard as it can while the followers run on wall-clock timers
# with delayed V2V data (platoon run scenarios/hil.yaml --mode realtime --v2v-delay-s 0.1).
name: hil
seed: 5
duration_s: 45
step_s: 0.1
road: {length_m: 3000}
# A real drivetrain: Ploeg et al. (2011, 2014) identify a first-order lag of about 0.1 s and a
# delay of about 0.1-0.2 s for a Prius-class car (v2x.md); 0.6 s stays string stable with them.
vehicle: {actuator_lag_s: 0.1, actuator_delay_s: 0.1}
demand: {flow_vph: 2400, cav_share: 0.8, arrivals: uniform, until_s: 12}
incidents:
  - {start_s: 25, duration_s: 10, speed_kmh: 0, position_m: 640}
