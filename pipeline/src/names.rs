//! Topic and frame names the pipeline uses by default, declared once: the nodes' parameter
//! defaults, the bag drivers, the importers and the simulator all take them from here.

/// Raw detections in the vehicle frame (`vision_msgs/Detection3DArray`).
pub const DETECTIONS_TOPIC: &str = "/detections";
/// Ego transforms `map -> base_link` (`tf2_msgs/TFMessage`).
pub const TF_TOPIC: &str = "/tf";
/// Static transforms such as `base_link -> camera` (`tf2_msgs/TFMessage`, latched).
pub const TF_STATIC_TOPIC: &str = "/tf_static";
/// The camera's calibration (`sensor_msgs/CameraInfo`, latched), so that tracks can be written
/// back as KITTI results.
pub const CAMERA_INFO_TOPIC: &str = "/camera_info";
/// Tracks in the world frame (`autoware_perception_msgs/TrackedObjects`).
pub const TRACKS_TOPIC: &str = "/tracks";
/// Multi-modal forecasts (`autoware_perception_msgs/PredictedObjects`).
pub const PREDICTIONS_TOPIC: &str = "/predictions";
/// The model version that forecast each `/predictions` frame (`ppt_msgs/ModelVersion`, one
/// message per frame with its header).
pub const MODEL_VERSION_TOPIC: &str = "/predictions/model";
/// Markers of the tracks and the ego for RViz and Foxglove (`visualization_msgs/MarkerArray`).
pub const TRACK_MARKERS_TOPIC: &str = "/tracks/markers";
/// Markers of the forecast modes (`visualization_msgs/MarkerArray`).
pub const PREDICTION_MARKERS_TOPIC: &str = "/predictions/markers";
/// Ground-truth objects of simulated and imported bags (`autoware_perception_msgs/TrackedObjects`).
pub const GROUND_TRUTH_TOPIC: &str = "/ground_truth";

/// World frame of the tracks and forecasts.
pub const MAP_FRAME: &str = "map";
/// Vehicle frame of the detections.
pub const BASE_FRAME: &str = "base_link";
/// Camera frame of imported bags.
pub const CAMERA_FRAME: &str = "camera";

/// Detector name that detections without one are tagged with (the `detections` node's default).
pub const DEFAULT_DETECTOR: &str = "primary";
