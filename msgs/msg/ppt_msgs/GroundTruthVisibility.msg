# Visibility of every ground-truth object of one frame to an ideal sensor on the ego
# (ppt-ros). Published by `ppt sim` on /ground_truth/visibility beside /ground_truth, one
# message per ground-truth message with the same header stamp; header.frame_id is the sensor's
# frame (base_link). Objects not marked visible are don't-care for `ppt eval tracking`.

std_msgs/Header header

# The rule that set each object's visible flag.
float32 max_range_m
float32 fov_deg
float32 max_occluded_fraction

# One entry per object of the ground-truth message, in its order.
ObjectVisibility[] objects
