# Ground truth of every vehicle on the road at one sim step, published on /world/state.
# The vehicle arrays are parallel: index i of every array describes the same vehicle.
# Positions are of the front bumper, measured along the lane from the road's start (frame "road").

# Vehicle class values (wire values of platoon.types.VehicleClass).
uint8 CLASS_HUMAN=0  # non-CACC, human-driven (RPA car-following model)
uint8 CLASS_CAV=1    # connected automated vehicle

# Link mode values (wire values of platoon.types.LinkMode): as V2VBeacon's.
uint8 LINK_COOPERATIVE=0  # fresh V2V of the vehicle ahead (or none needed; every non-CAV)
uint8 LINK_RADAR=1        # V2V stale or lost: radar-only control with a larger time gap
uint8 LINK_SAFE_STOP=2    # radar lost too: a safe stop, hazard lights on
uint8 LINK_FALLBACK=3     # the platform's watchdog brakes the vehicle, hazard lights on

# stamp: sim time of the state (s, sim clock); frame_id: "road".
std_msgs/Header header

uint64 step        # sim step index, the lockstep key (steps)
uint32 collisions  # collisions so far in the run (count)

uint32[] vehicle_id     # vehicle ids (unitless)
uint8[] vehicle_class   # CLASS_* constants
int8[] lane             # lane index: 0 = rightmost main lane, 1, 2, ... to the left; -1 - r = the acceleration lane of on-ramp r (unitless)
float64[] position_m    # front bumper position along the lane from the road start, m, frame road
float64[] speed_mps     # longitudinal speed along the lane, m/s, frame road
float64[] accel_mps2    # longitudinal acceleration along the lane, m/s^2, frame road
float32[] length_m      # vehicle length, bumper to bumper, m
uint32[] platoon_id     # platoon the vehicle belongs to; 0 = in no platoon (unitless)
uint8[] role            # ROLE_* constants of V2VBeacon (0 none, 1 leader, 2 follower, 3 joining)
float64[] fuel_rate_lps # instantaneous fuel consumption rate, L/s
uint8[] link_mode       # LINK_* constants: what each vehicle drives on

platoon_msgs/Signature signature  # the signer's, over the rest of the message (platoon.security; all zero: unsigned)
