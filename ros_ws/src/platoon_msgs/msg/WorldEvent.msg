# Something the traffic world wants in the record, published on /world/events.

# Kind values (wire values of platoon.types.EventKind).
uint8 KIND_TAKEOVER=1   # a CAV stopped answering; the world drives it as a non-connected vehicle
uint8 KIND_COLLISION=2  # a collision
uint8 KIND_ENTER=3      # a vehicle entered the road
uint8 KIND_EXIT=4       # a vehicle left the road
uint8 KIND_RADAR=5      # a CAV's V2V link degraded: radar-only control, out of its platoon
uint8 KIND_COOPERATIVE=6  # it recovered: cooperative control again
uint8 KIND_SAFE_STOP=7  # its radar was lost too: a safe stop, hazard lights on
uint8 KIND_FALLBACK=8   # its controller missed the deadline: the platform's watchdog brakes it
uint8 KIND_HANDBACK=9   # its controller took over again from the watchdog's state
uint8 KIND_REJECTED=10  # messages refused at the world (bad signature, replay, implausible, ...): counts by reason
uint8 KIND_MISBEHAVIOUR=11  # a sender that lies with a valid key: a CAV distrusts it, or it equivocates

# stamp: sim time of the event (s, sim clock); frame_id: "road".
std_msgs/Header header

uint64 step        # sim step index of the event (steps)
uint8 kind         # one of the KIND_* constants
uint32 vehicle_id  # the vehicle concerned (unitless)
string detail      # human-readable detail (free text, UTF-8)
