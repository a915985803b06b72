# This message defines meta information for a camera.
# (ros2/common_interfaces sensor_msgs; fields as upstream, comments shortened.)

# Time of image acquisition, camera coordinate frame ID
std_msgs/Header header

# Image dimensions with which the camera was calibrated.
uint32 height
uint32 width

# The distortion model used. Supported models are listed in
# sensor_msgs/distortion_models.hpp.
string distortion_model

# The distortion parameters, size depending on the distortion model.
float64[] d

# Intrinsic camera matrix for the raw (distorted) images (3x3 row-major).
float64[9]  k

# Rectification matrix (stereo cameras only), 3x3 row-major.
float64[9]  r

# Projection/camera matrix (3x4 row-major): projects 3D points in the
# rectified camera frame to pixels of the rectified image.
float64[12] p

# Operational parameters (binning, region of interest).
uint32 binning_x
uint32 binning_y

RegionOfInterest roi
