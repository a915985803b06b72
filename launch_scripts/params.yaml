# Example parameters for the ppt pipeline nodes, in the `ros2 run --params-file` layout.
# `ppt node NAME --help-params` lists every parameter with its default.
/**:
  ros__parameters:
    use_sim_time: true        # take time from /clock (ppt play --clock)
    qos_depth: 1000           # reliable keep-last depth of every topic
    diagnostics_period_s: 5.0

detections:
  ros__parameters:
    input_topics: [/detections]
    input_detectors: [primary]
    input_formats: [vision]   # vision (Detection3DArray) or autoware (DetectedObjects)
    output_prefix: /detections/valid
    max_age_s: 2.0
    max_future_s: 0.5
    keep_unknown_class: false

tracker:
  ros__parameters:
    input_topic: /detections/valid/primary
    detector: primary
    tf_topic: /tf
    output_topic: /tracks
    config: ""                # empty: shipped configs/tracker/ab3dmot.toml
    map_frame: map
    base_frame: base_link
    max_pending: 10

echo:
  ros__parameters:
    topics: [/tracks]
    types: [autoware_perception_msgs/msg/TrackedObjects]
    output: /tmp/ppt_tracks_bag
    idle_timeout_s: 0.0
