# Reduced subset of PX4's BatteryStatus: the leading fields of the real message, with their real
# names and types, enough for sysid's own bags. A bag recorded from PX4 carries its full
# definition (ROS1, MCAP, newer rosbag2); for an older .db3 pass the real px4_msgs with --msg-dir.
uint64 timestamp			# time since system start (microseconds)
bool connected				# Whether or not a battery is connected, based on a voltage threshold
float32 voltage_v			# Battery voltage in volts, 0 if unknown
float32 current_a			# Battery current in amperes, -1 if unknown
float32 current_average_a	# Battery current average in amperes (for FW average in level flight), -1 if unknown
float32 discharged_mah		# Discharged amount in mAh, -1 if unknown
float32 remaining			# From 1 to 0, -1 if unknown
float32 scale				# Power scaling factor, >= 1, or -1 if unknown
float32 time_remaining_s	# predicted time in seconds remaining until battery is empty under previous averaged load, NAN if unknown
float32 temperature			# temperature of the battery. NaN if unknown
uint8 cell_count			# Number of cells, 0 if unknown
