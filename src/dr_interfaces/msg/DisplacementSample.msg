# One sample of the measured displacements of the primary structure and the absorber.

# Stamp of the sample (sim time in simulation); frame_id names the sensor frame.
std_msgs/Header header

# Index of this sample since the start of the run (0, 1, 2, ...).
uint64 sample

# Displacement of the primary structure, m (absolute, as measured).
float64 x_p

# Displacement of the absorber mass, m (absolute, as measured).
float64 x_a

# Excitation force acting on the primary structure at this sample, N.
# NaN if unknown (e.g. on real hardware without a force sensor).
float64 excitation
