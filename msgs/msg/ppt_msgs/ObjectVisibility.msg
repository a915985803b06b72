# How one ground-truth object appears to the ego's sensor (ppt-ros; see GroundTruthVisibility).

# The object's id: the same UUID as its TrackedObject.object_id on /ground_truth.
unique_identifier_msgs/UUID object_id

# Ground-plane distance from the sensor (base_link origin) to the box centre, metres.
float32 range_m

# Bearing of the box centre in base_link (0 ahead, positive to the left), radians.
float32 bearing_rad

# The box centre lies within the sensor's horizontal field of view.
bool in_fov

# Share of the box's bearing interval that nearer objects cover, nearest first
# (0 = free view, 1 = hidden): the counterpart of KITTI's occlusion field.
float32 occluded_fraction

# range_m <= max_range_m and in_fov and occluded_fraction < max_occluded_fraction.
bool visible
