# The model that forecast one frame of predictions (ppt-ros). Published by `ppt node forecaster`
# on /predictions/model right after each /predictions message, with that message's header, so a
# recording says which model version made every frame (issue #18: a forecaster following a model
# registry swaps versions between frames).

std_msgs/Header header

# The registry version that forecast the frame (vNNNN), 0 when the forecaster does not follow a
# model registry.
uint32 version

# The forecaster's `model` parameter: `cv` (constant velocity), `default` (the shipped model), a
# model folder, or the model registry whose version `version` is.
string model
