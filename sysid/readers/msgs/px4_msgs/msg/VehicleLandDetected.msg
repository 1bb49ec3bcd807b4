# Reduced subset of PX4's VehicleLandDetected (v1.14): the leading fields of the real message,
# with their real names and types, enough for sysid's own bags. A bag recorded from PX4 carries
# its full definition (ROS1, MCAP, newer rosbag2); for an older .db3 pass the real px4_msgs with
# --msg-dir.
uint64 timestamp	# time since system start (microseconds)
bool freefall		# true if vehicle is currently in free-fall
bool ground_contact	# true if vehicle has ground contact but is not landed (1. stage)
bool maybe_landed	# true if the vehicle might have landed (2. stage)
bool landed		# true if vehicle is currently landed on the ground (3. stage)
