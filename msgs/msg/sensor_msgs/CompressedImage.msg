# This message contains a compressed image.
# (ros2/common_interfaces sensor_msgs; fields as upstream, comments shortened.)

std_msgs/Header header # Header timestamp should be acquisition time of image
                       # Header frame_id should be optical frame of camera

string format          # Specifies the format of the data
                       #   Acceptable values differ by implementation but usually include "jpeg", "png"

uint8[] data           # Compressed image buffer
