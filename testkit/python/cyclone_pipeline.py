"""Cyclone DDS interop: publishes /tf (tf2_msgs/TFMessage) and /detections
(vision_msgs/Detection3DArray) from Eclipse Cyclone DDS with IDL types defined here, and
subscribes to /tracks (autoware_perception_msgs/TrackedObjects) and /predictions
(autoware_perception_msgs/PredictedObjects) from the ppt nodes.

    python cyclone_pipeline.py FRAMES

Prints `received N tracks frames, M objects` and `received N predictions frames, P paths` and
exits 0 when every frame came back with a tracked car where the detection put it (x = ego x +
10 m) and with a forecast of it that, once the track has a few frames, ends 15 m further along
x (the car moves with the ego at 5 m/s; constant velocity over 3 s). Run inside scripts/netns
only.
"""

import sys
import time
from dataclasses import dataclass, field

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, sequence, uint8, float32, float64, int32, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


def ros(name):
    pkg, typ = name.split("/")
    return f"{pkg}::msg::dds_::{typ}_"


@dataclass
class Time(IdlStruct, typename=ros("builtin_interfaces/Time")):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename=ros("std_msgs/Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Vector3(IdlStruct, typename=ros("geometry_msgs/Vector3")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point(IdlStruct, typename=ros("geometry_msgs/Point")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point32(IdlStruct, typename=ros("geometry_msgs/Point32")):
    x: float32 = 0.0
    y: float32 = 0.0
    z: float32 = 0.0


@dataclass
class Quaternion(IdlStruct, typename=ros("geometry_msgs/Quaternion")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename=ros("geometry_msgs/Pose")):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename=ros("geometry_msgs/PoseWithCovariance")):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Twist(IdlStruct, typename=ros("geometry_msgs/Twist")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename=ros("geometry_msgs/TwistWithCovariance")):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Accel(IdlStruct, typename=ros("geometry_msgs/Accel")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class AccelWithCovariance(IdlStruct, typename=ros("geometry_msgs/AccelWithCovariance")):
    accel: Accel = field(default_factory=Accel)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Transform(IdlStruct, typename=ros("geometry_msgs/Transform")):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename=ros("geometry_msgs/TransformStamped")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename=ros("tf2_msgs/TFMessage")):
    transforms: sequence[TransformStamped] = field(default_factory=list)


@dataclass
class ObjectHypothesis(IdlStruct, typename=ros("vision_msgs/ObjectHypothesis")):
    class_id: str = ""
    score: float64 = 0.0


@dataclass
class ObjectHypothesisWithPose(IdlStruct, typename=ros("vision_msgs/ObjectHypothesisWithPose")):
    hypothesis: ObjectHypothesis = field(default_factory=ObjectHypothesis)
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)


@dataclass
class BoundingBox3D(IdlStruct, typename=ros("vision_msgs/BoundingBox3D")):
    center: Pose = field(default_factory=Pose)
    size: Vector3 = field(default_factory=Vector3)


@dataclass
class Detection3D(IdlStruct, typename=ros("vision_msgs/Detection3D")):
    header: Header = field(default_factory=Header)
    results: sequence[ObjectHypothesisWithPose] = field(default_factory=list)
    bbox: BoundingBox3D = field(default_factory=BoundingBox3D)
    id: str = ""


@dataclass
class Detection3DArray(IdlStruct, typename=ros("vision_msgs/Detection3DArray")):
    header: Header = field(default_factory=Header)
    detections: sequence[Detection3D] = field(default_factory=list)


@dataclass
class UUID(IdlStruct, typename=ros("unique_identifier_msgs/UUID")):
    uuid: array[uint8, 16] = field(default_factory=lambda: [0] * 16)


@dataclass
class ObjectClassification(IdlStruct, typename=ros("autoware_perception_msgs/ObjectClassification")):
    label: uint8 = 0
    probability: float32 = 0.0


@dataclass
class TrackedObjectKinematics(IdlStruct, typename=ros("autoware_perception_msgs/TrackedObjectKinematics")):
    pose_with_covariance: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist_with_covariance: TwistWithCovariance = field(default_factory=TwistWithCovariance)
    acceleration_with_covariance: AccelWithCovariance = field(default_factory=AccelWithCovariance)
    orientation_availability: uint8 = 0
    is_stationary: bool = False


@dataclass
class Polygon(IdlStruct, typename=ros("geometry_msgs/Polygon")):
    points: sequence[Point32] = field(default_factory=list)


@dataclass
class Shape(IdlStruct, typename=ros("autoware_perception_msgs/Shape")):
    type: uint8 = 0
    footprint: Polygon = field(default_factory=Polygon)
    dimensions: Vector3 = field(default_factory=Vector3)


@dataclass
class TrackedObject(IdlStruct, typename=ros("autoware_perception_msgs/TrackedObject")):
    object_id: UUID = field(default_factory=UUID)
    existence_probability: float32 = 0.0
    classification: sequence[ObjectClassification] = field(default_factory=list)
    kinematics: TrackedObjectKinematics = field(default_factory=TrackedObjectKinematics)
    shape: Shape = field(default_factory=Shape)


@dataclass
class TrackedObjects(IdlStruct, typename=ros("autoware_perception_msgs/TrackedObjects")):
    header: Header = field(default_factory=Header)
    objects: sequence[TrackedObject] = field(default_factory=list)


@dataclass
class Duration(IdlStruct, typename=ros("builtin_interfaces/Duration")):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class PredictedPath(IdlStruct, typename=ros("autoware_perception_msgs/PredictedPath")):
    path: sequence[Pose] = field(default_factory=list)
    time_step: Duration = field(default_factory=Duration)
    confidence: float32 = 0.0


@dataclass
class PredictedObjectKinematics(IdlStruct, typename=ros("autoware_perception_msgs/PredictedObjectKinematics")):
    initial_pose_with_covariance: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    initial_twist_with_covariance: TwistWithCovariance = field(default_factory=TwistWithCovariance)
    initial_acceleration_with_covariance: AccelWithCovariance = field(default_factory=AccelWithCovariance)
    predicted_paths: sequence[PredictedPath] = field(default_factory=list)


@dataclass
class PredictedObject(IdlStruct, typename=ros("autoware_perception_msgs/PredictedObject")):
    object_id: UUID = field(default_factory=UUID)
    existence_probability: float32 = 0.0
    classification: sequence[ObjectClassification] = field(default_factory=list)
    kinematics: PredictedObjectKinematics = field(default_factory=PredictedObjectKinematics)
    shape: Shape = field(default_factory=Shape)


@dataclass
class PredictedObjects(IdlStruct, typename=ros("autoware_perception_msgs/PredictedObjects")):
    header: Header = field(default_factory=Header)
    objects: sequence[PredictedObject] = field(default_factory=list)


T0 = 1_767_225_600
DT_NS = 100_000_000


def main():
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    qos = Qos(
        Policy.Reliability.Reliable(max_blocking_time=1_000_000_000),
        Policy.History.KeepLast(1000),
    )
    dp = DomainParticipant(int(__import__("os").environ.get("ROS_DOMAIN_ID", "0")))
    tf_writer = DataWriter(dp, Topic(dp, "rt/tf", TFMessage, qos=qos), qos=qos)
    det_writer = DataWriter(dp, Topic(dp, "rt/detections", Detection3DArray, qos=qos), qos=qos)
    reader = DataReader(dp, Topic(dp, "rt/tracks", TrackedObjects, qos=qos), qos=qos)
    pred_reader = DataReader(dp, Topic(dp, "rt/predictions", PredictedObjects, qos=qos), qos=qos)

    deadline = time.time() + 30
    while time.time() < deadline:
        if (det_writer.get_publication_matched_status().current_count > 0
                and tf_writer.get_publication_matched_status().current_count > 0
                and reader.get_subscription_matched_status().current_count > 0
                and pred_reader.get_subscription_matched_status().current_count > 0):
            break
        time.sleep(0.05)
    else:
        print("no ppt nodes matched", flush=True)
        return 2
    time.sleep(1.0)

    got = {}
    preds = {}

    def take_all():
        for s in reader.take(N=100):
            got[(s.header.stamp.sec, s.header.stamp.nanosec)] = s
        for s in pred_reader.take(N=100):
            preds[(s.header.stamp.sec, s.header.stamp.nanosec)] = s
    for i in range(frames):
        ns = i * DT_NS
        stamp = Time(sec=T0 + ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        ego_x = 0.5 * i
        tf_writer.write(TFMessage(transforms=[TransformStamped(
            header=Header(stamp=stamp, frame_id="map"),
            child_frame_id="base_link",
            transform=Transform(translation=Vector3(x=ego_x)),
        )]))
        header = Header(stamp=stamp, frame_id="base_link")
        center = Pose(position=Point(x=10.0, z=0.8))
        det_writer.write(Detection3DArray(header=header, detections=[Detection3D(
            header=header,
            results=[ObjectHypothesisWithPose(
                hypothesis=ObjectHypothesis(class_id="car", score=0.9),
                pose=PoseWithCovariance(pose=center),
            )],
            bbox=BoundingBox3D(center=center, size=Vector3(x=4.0, y=1.8, z=1.5)),
        )]))
        time.sleep(0.05)
        take_all()
    end = time.time() + 5
    while (len(got) < frames or len(preds) < frames) and time.time() < end:
        take_all()
        time.sleep(0.05)

    objects = sum(len(s.objects) for s in got.values())
    print(f"received {len(got)} tracks frames, {objects} objects", flush=True)
    ok = len(got) == frames
    for (sec, nsec), s in got.items():
        i = ((sec - T0) * 1_000_000_000 + nsec) // DT_NS
        xs = [o.kinematics.pose_with_covariance.pose.position.x for o in s.objects]
        if not any(abs(x - (0.5 * i + 10.0)) < 0.5 for x in xs):
            print(f"frame {i}: no track near x={0.5 * i + 10.0}: {xs}", flush=True)
            ok = False
    paths = sum(len(o.kinematics.predicted_paths) for s in preds.values() for o in s.objects)
    print(f"received {len(preds)} predictions frames, {paths} paths", flush=True)
    ok = ok and len(preds) == frames
    for (sec, nsec), s in preds.items():
        i = ((sec - T0) * 1_000_000_000 + nsec) // DT_NS
        if i < 5:
            continue  # the track's velocity is still settling
        x = 0.5 * i + 10.0
        ahead = [
            p.path[-1].position.x - x
            for o in s.objects
            for p in o.kinematics.predicted_paths
            if p.path and abs(o.kinematics.initial_pose_with_covariance.pose.position.x - x) < 0.5
        ]
        # Paths arrive in the map frame and head the right way: one of the modes ends near the
        # 15 m that 3 s at 5 m/s give. Within 2 m: with 1 to 1.3 s of history (frames 9-12) the
        # shipped model's nearest mode ends 1.0-1.1 m off; its accuracy is the shipped_model test's.
        if not any(abs(d - 15.0) < 2.0 for d in ahead):
            print(f"frame {i}: no forecast 15 m ahead of x={x}: {ahead}", flush=True)
            ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
