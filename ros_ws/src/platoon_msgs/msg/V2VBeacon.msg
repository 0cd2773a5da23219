# The V2V state a connected automated vehicle (CAV) broadcasts every sim step, published on
# /vehicle_<id>/beacon (a receiver subscribes to the vehicles it needs).
# Positions are of the front bumper, measured along the lane from the road's start (frame "road").

# Role values (wire values of platoon.types.Role).
uint8 ROLE_NONE=0      # a non-connected vehicle, or a CAV not yet assigned
uint8 ROLE_LEADER=1    # leads a platoon (possibly of one)
uint8 ROLE_FOLLOWER=2  # platoon member behind the leader
uint8 ROLE_JOINING=3   # catching up with a platoon ahead

# Link mode values (wire values of platoon.types.LinkMode).
uint8 LINK_COOPERATIVE=0  # fresh V2V of the vehicle ahead (or none needed)
uint8 LINK_RADAR=1        # V2V stale or lost: radar-only control with a larger time gap
uint8 LINK_SAFE_STOP=2    # radar lost too: a safe stop, hazard lights on
uint8 LINK_FALLBACK=3     # the platform's watchdog brakes the vehicle, hazard lights on

# stamp: sim time of the state (s, sim clock); frame_id: "road".
std_msgs/Header header

uint32 vehicle_id     # sender's vehicle id (unitless)
int8 lane             # lane index: 0 = rightmost main lane; -1 - r = on-ramp r's acceleration lane (unitless)
float64 position_m    # front bumper position along the lane from the road start, m, frame road
float64 speed_mps     # longitudinal speed along the lane, m/s, frame road
float64 accel_mps2    # longitudinal acceleration along the lane, m/s^2, frame road
float32 length_m      # vehicle length, bumper to bumper, m
uint32 platoon_id     # platoon the sender belongs to; 0 = in no platoon (unitless)
uint16 platoon_index  # place in the platoon: 0 = leader, 1 = first follower, ... (unitless)
uint8 role            # one of the ROLE_* constants
uint32 seq            # per-sender sequence number, +1 per beacon; 0 = a hello: the node is up, the vehicle not yet on the road (unitless)
uint64 step           # sim step index of the state, the lockstep key (steps)
uint8 link_mode       # one of the LINK_* constants: what the vehicle drives on
uint32 distrusted_id  # a connected vehicle ahead whose beacons this vehicle distrusts (it drives on radar); 0 = none (unitless)

platoon_msgs/Signature signature  # the signer's, over the rest of the message (platoon.security; all zero: unsigned)
