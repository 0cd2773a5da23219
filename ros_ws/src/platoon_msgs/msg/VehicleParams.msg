# A CAV node's announced parameters, published latched (reliable + transient local, depth 1) on
# /vehicle_<id>/params: the vehicle and controller parameters it runs with.

# stamp: sim time the parameters were announced (s, sim clock); frame_id: "road".
std_msgs/Header header

uint32 vehicle_id   # the announcing vehicle's id (unitless)
float64 mass_kg     # vehicle mass, kg (eqs 1-6)
float64 power_kw    # engine power, kW (eq 1)
float64 time_gap_s  # desired time gap h_des of the controller, s (eq 11)
float64 gain_per_s  # controller gain lambda, 1/s (eq 12)

platoon_msgs/Signature signature  # the signer's, over the rest of the message (platoon.security; all zero: unsigned)
