# This message is used to specify a region of interest within an image.
# (ros2/common_interfaces sensor_msgs; fields as upstream, comments shortened.)

uint32 x_offset  # Leftmost pixel of the ROI
uint32 y_offset  # Topmost pixel of the ROI
uint32 height    # Height of ROI
uint32 width     # Width of ROI

# True if a distinct rectified ROI should be calculated from the "raw"
# ROI in this message.
bool do_rectify
