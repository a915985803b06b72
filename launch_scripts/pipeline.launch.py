"""ROS 2 launch file of the ppt pipeline: the four `ppt node` processes (detections ->
tracker -> forecaster -> recorder), optionally an echo bag of /tracks and /predictions and
`ppt play`, with a params file and remaps.

    ros2 launch launch_scripts/pipeline.launch.py params:=launch_scripts/params.yaml \
        bag:=/path/to/bag dataset:=/tmp/ppt_dataset model:=default \
        record:=/tmp/tracks_bag detections_topic:=/detections

Each node is an ExecuteProcess of the `ppt` binary (set `ppt:=` when it is not on PATH), so
no ament package is needed.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration
import os

HERE = os.path.dirname(os.path.abspath(__file__))


def nodes(context):
    ppt = LaunchConfiguration("ppt").perform(context)
    params = LaunchConfiguration("params").perform(context)
    detections_topic = LaunchConfiguration("detections_topic").perform(context)
    tracks_topic = LaunchConfiguration("tracks_topic").perform(context)
    predictions_topic = LaunchConfiguration("predictions_topic").perform(context)
    dataset = LaunchConfiguration("dataset").perform(context)
    model = LaunchConfiguration("model").perform(context)
    record = LaunchConfiguration("record").perform(context)
    bag = LaunchConfiguration("bag").perform(context)
    rate = LaunchConfiguration("rate").perform(context)

    def node(name, *extra):
        return ExecuteProcess(
            cmd=[ppt, "node", name, "--ros-args", "--params-file", params, *extra],
            name=name,
            output="screen",
            sigterm_timeout="5",
        )

    remap_tracks = ["-r", f"/tracks:={tracks_topic}"]
    remap_predictions = ["-r", f"/predictions:={predictions_topic}"]
    actions = [
        node("detections", "-r", f"/detections:={detections_topic}"),
        node("tracker", *remap_tracks),
        node("forecaster", *remap_tracks, *remap_predictions,
             *(["-p", f"model:={model}"] if model else [])),
        node("recorder", *remap_tracks,
             *(["-p", f"output:={dataset}"] if dataset else [])),
    ]
    if record:
        actions.append(
            node("echo", "-p", f"output:={record}",
                 "-p", "topics:=[/tracks, /predictions]",
                 "-p", "types:=[autoware_perception_msgs/msg/TrackedObjects, "
                       "autoware_perception_msgs/msg/PredictedObjects]",
                 *remap_tracks, *remap_predictions)
        )
    if bag:
        actions.append(
            ExecuteProcess(
                cmd=[ppt, "play", bag, "--clock", "--rate", rate,
                     "--topics", "/tf,/detections",
                     "--wait-subscribers", "1", "--start-delay", "2",
                     "--", "-r", f"/detections:={detections_topic}"],
                name="play",
                output="screen",
            )
        )
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("ppt", default_value="ppt"),
        DeclareLaunchArgument("params", default_value=os.path.join(HERE, "params.yaml")),
        DeclareLaunchArgument("detections_topic", default_value="/detections"),
        DeclareLaunchArgument("tracks_topic", default_value="/tracks"),
        DeclareLaunchArgument("predictions_topic", default_value="/predictions"),
        DeclareLaunchArgument("dataset", default_value=""),
        DeclareLaunchArgument("model", default_value=""),
        DeclareLaunchArgument("record", default_value=""),
        DeclareLaunchArgument("bag", default_value=""),
        DeclareLaunchArgument("rate", default_value="1.0"),
        OpaqueFunction(function=nodes),
    ])
