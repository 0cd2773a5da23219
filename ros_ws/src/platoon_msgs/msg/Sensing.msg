# What a CAV's on-board sensors and the world tell it each sim step, published on
# /vehicle_<id>/sensing: radar-like sensing of the vehicle ahead in the same lane, the vehicle's
# own localisation (lane included), an imposed hold (incident), the tactical layer's speed cap and
# the lockstep command count. The end of an on-ramp's acceleration lane is sensed as a stopped
# obstacle: valid, ahead_id 0, spacing_m = gap_m = the distance to the lane's end.
# Distances are measured along the lane (frame "road").

# stamp: sim time of the measurement (s, sim clock); frame_id: "road".
std_msgs/Header header

uint32 vehicle_id         # the sensing vehicle's id (unitless)
bool valid                # false when nothing is in range ahead; the ahead_* fields, gap_m and spacing_m are then meaningless
uint32 ahead_id           # id of the vehicle ahead; 0 = a stopped obstacle (an acceleration lane's end) (unitless)
float64 gap_m             # bumper-to-bumper distance: ahead's rear bumper to own front bumper, m, frame road
float64 spacing_m         # front-to-front distance x_ahead - x_own (the paper's spacing), m, frame road
float64 ahead_speed_mps   # speed of the vehicle ahead along the lane, m/s, frame road
float64 ahead_accel_mps2  # acceleration of the vehicle ahead along the lane, m/s^2, frame road
uint64 step               # sim step index of the measurement, the lockstep key (steps)
float64 own_position_m    # own front bumper position along the lane from the road start, m, frame road
float64 own_speed_mps     # own speed along the lane, m/s, frame road
int8 own_lane             # own lane: 0 = rightmost main lane; -1 - r = on-ramp r's acceleration lane (unitless)
bool speed_capped         # the world's lane-change layer caps the speed (a vehicle drifting back to find a gap to its exit)
float64 speed_cap_mps     # that cap while speed_capped is true, m/s, frame road (0 otherwise)
bool hold                 # an incident: brake to hold_speed_mps now, as hard as it takes
float64 hold_speed_mps    # speed to hold while hold is true, m/s, frame road (0 otherwise)
uint32 command_seq        # lockstep: number of commands the coordinator has sent this vehicle so far (count)
bool on_road              # false once the vehicle has left the road; its node may stop
bool ahead_connected      # the vehicle ahead is a live CAV that beaconed this step's state (lockstep: wait for that beacon)
bool fallback             # the platform's watchdog drives this vehicle: take own_* as the state and beacon it to hand back

platoon_msgs/Signature signature  # the signer's, over the rest of the message (platoon.security; all zero: unsigned)
