# A coordinator command to one CAV, published on /vehicle_<id>/command.

# Kind values (wire values of platoon.types.CommandKind).
uint8 KIND_JOIN=1         # catch up with and join behind target_vehicle_id
uint8 KIND_LEAD=2         # lead platoon platoon_id (a new one if it has no members yet)
uint8 KIND_LEAVE=3        # leave the platoon and drive alone
uint8 KIND_CHANGE_LANE=4  # move to target_lane
uint8 KIND_FOLLOW=5       # joined: follow in platoon platoon_id at the platoon's speed

# stamp: sim time the command was issued (s, sim clock); frame_id: "road".
std_msgs/Header header

uint32 vehicle_id          # the commanded vehicle's id (unitless)
uint8 kind                 # one of the KIND_* constants
uint32 platoon_id          # platoon concerned; 0 = none (unitless)
uint32 target_vehicle_id   # JOIN: the vehicle to join behind (unitless)
uint8 target_lane          # CHANGE_LANE: the lane to move to (unitless)
float64 catchup_speed_mps  # JOIN: speed cap while catching up, m/s, frame road
float64 catchup_timeout_s  # JOIN: after this long without joining, lead a new platoon, s (sim time)
uint32 seq                 # per-vehicle command number, 1, 2, ... (unitless)
uint16 platoon_index       # the vehicle's place in the platoon: 0 = leader, 1 = first follower, ... (unitless)

platoon_msgs/Signature signature  # the signer's, over the rest of the message (platoon.security; all zero: unsigned)
