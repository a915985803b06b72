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
    config: ""                # empty: shipped configs/tracker/ab3dmot.toml; PointRCNN logits:
                              # configs/tracker/ab3dmot_pointrcnn.toml
    map_frame: map
    base_frame: base_link
    max_pending: 10

forecaster:
  ros__parameters:
    input_topic: /tracks
    output_topic: /predictions
    model: ""                 # ppt train output folder; empty: constant velocity
    modes: 0                  # K paths per object, most probable first (0: all the model gives)
    horizon_s: 0.0            # 0: the model's horizon (3 s for constant velocity)
    max_agents: 64            # most objects in one scene; frames with more are split
    every_frame: false        # true: forecast every frame even when newer ones wait (bursts)

recorder:
  ros__parameters:
    input_topic: /tracks
    output: /tmp/ppt_dataset  # dataset folder: shard_NNNNN/ (trajectories.parquet + manifest.json)
    shard_seconds: 60.0
    detector: primary
    tracker_config: ""        # for the provenance; empty: shipped configs/tracker/ab3dmot.toml
    log: live
    bag: ""                   # also a rosbag2 bag of what it received (empty: none)
    detections_topic: ""      # raw detections to add to that bag (empty: none)
    idle_timeout_s: 0.0

echo:
  ros__parameters:
    topics: [/tracks]
    types: [autoware_perception_msgs/msg/TrackedObjects]
    output: /tmp/ppt_tracks_bag
    idle_timeout_s: 0.0
