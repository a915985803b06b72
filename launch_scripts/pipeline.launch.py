"""ROS 2 launch file of the ppt pipeline: the `ppt node` processes (detections, tracker,
echo recorder) and optionally `ppt play`, with a params file and remaps.

    ros2 launch launch_scripts/pipeline.launch.py params:=launch_scripts/params.yaml \
        bag:=/path/to/bag record:=/tmp/tracks_bag detections_topic:=/detections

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

    actions = [
        node("detections", "-r", f"/detections:={detections_topic}"),
        node("tracker", "-r", f"/tracks:={tracks_topic}"),
    ]
    if record:
        actions.append(
            node("echo", "-p", f"output:={record}", "-r", f"/tracks:={tracks_topic}")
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
        DeclareLaunchArgument("record", default_value=""),
        DeclareLaunchArgument("bag", default_value=""),
        DeclareLaunchArgument("rate", default_value="1.0"),
        OpaqueFunction(function=nodes),
    ])
