# The distance between stereodist's two targets, with its 1-sigma uncertainty and the
# safety state (stereodist.measurement/1, docs/stream-schema.md), in ROS units (m, s).
# header.stamp: capture time of the pair (source clock); header.frame_id: the frame of
# the targets' points (stereodist_left_optical_frame).
std_msgs/Header header
uint8 VALID=0
uint8 DEGRADED=1
uint8 INVALID=2
uint8 state             # VALID: use distance; DEGRADED: usable with care; INVALID: do not
string[] reasons        # why the state is not VALID (stable prefixes, docs/live.md)
float64 distance        # m; NaN unless measured (always NaN when INVALID)
float64 sigma           # m, 1-sigma of distance; NaN when distance is NaN
float64 closing_speed   # m/s, positive when the targets approach; NaN when unknown
float64 time_to_contact # s; NaN when unknown
string target_a         # names of the two targets (e.g. red-circle-1, marker:7)
string target_b
int64 frame             # pair index in the source (-1: a watchdog alarm before any pair)
