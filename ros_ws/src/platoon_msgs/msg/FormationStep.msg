# Lockstep barrier from the coordinator, published on /platoon/formation_step: it has decided
# sim step `step`, and these vehicles were sent commands (parallel arrays).

# stamp: sim time of the step (s, sim clock); frame_id: "road".
std_msgs/Header header

uint64 step             # sim step index decided, the lockstep key (steps)
uint32[] vehicle_ids    # vehicles that were sent commands for this step (unitless)
uint32[] command_seqs   # per vehicle: seq of the last command it was sent (unitless)

platoon_msgs/Signature signature  # the signer's, over the rest of the message (platoon.security; all zero: unsigned)
