//! Type metadata: RIHS01 hashes against published values, rosbag2 schema text, DDS names,
//! constants and `.msg` defaults.

use std::collections::BTreeSet;

use ppt_msgs::autoware_perception_msgs::{
    DetectedObjectKinematics, ObjectClassification, PredictedTrafficLightState, Shape,
};
use ppt_msgs::builtin_interfaces::Time;
use ppt_msgs::geometry_msgs::{PoseWithCovariance, Quaternion};
use ppt_msgs::std_msgs::Header;
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::{registry, RosMessage};

const SEPARATOR: &str =
    "================================================================================";

/// RIHS01 values as published by ROS 2 Jazzy (`ros2 topic info -v`, rosbag2 `metadata.yaml`
/// `type_description_hash`). Recalled from ROS documentation and bags, not re-derived here.
#[test]
fn type_hashes_match_published_ros2_values() {
    assert_eq!(
        Header::type_hash(),
        "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"
    );
    assert_eq!(
        Time::type_hash(),
        "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"
    );
    assert_eq!(
        ppt_msgs::std_msgs::String::type_hash(),
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
}

#[test]
fn every_hash_is_well_formed_and_distinct() {
    let mut seen = BTreeSet::new();
    for info in registry::all() {
        let hex = info
            .type_hash
            .strip_prefix("RIHS01_")
            .unwrap_or_else(|| panic!("{}: {}", info.ros_type, info.type_hash));
        assert_eq!(hex.len(), 64, "{}", info.ros_type);
        assert!(hex
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)));
        assert!(seen.insert(hex), "duplicate hash for {}", info.ros_type);
    }
}

/// `MSG: pkg/Type` section names of a concatenated definition, in order.
fn sections(definition: &str) -> Vec<&str> {
    definition
        .split(&format!("\n{SEPARATOR}\n"))
        .skip(1)
        .map(|s| {
            s.lines()
                .next()
                .and_then(|l| l.strip_prefix("MSG: "))
                .unwrap_or_else(|| panic!("section without MSG line: {s:.40}"))
        })
        .collect()
}

#[test]
fn tf_message_definition_is_rosbag2_concatenation() {
    let msg = |p: &str| -> String {
        std::fs::read_to_string(format!("{}/msg/{p}.msg", env!("CARGO_MANIFEST_DIR")))
            .expect("read")
    };
    let mut expected = msg("tf2_msgs/TFMessage");
    // Dependencies of each type in sorted (std::set) order, depth first, each once.
    for dep in [
        "geometry_msgs/TransformStamped",
        "geometry_msgs/Transform",
        "geometry_msgs/Quaternion",
        "geometry_msgs/Vector3",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ] {
        expected.push_str(&format!("\n{SEPARATOR}\nMSG: {dep}\n"));
        expected.push_str(&msg(dep));
    }
    assert_eq!(TFMessage::definition(), expected);
}

#[test]
fn detection3d_array_dependency_order() {
    assert_eq!(
        sections(Detection3DArray::definition()),
        [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "vision_msgs/Detection3D",
            "vision_msgs/BoundingBox3D",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/Vector3",
            "vision_msgs/ObjectHypothesisWithPose",
            "geometry_msgs/PoseWithCovariance",
            "vision_msgs/ObjectHypothesis",
        ]
    );
    assert!(
        Time::definition().contains("uint32 nanosec") && sections(Time::definition()).is_empty()
    );
}

#[test]
fn every_definition_lists_exactly_its_transitive_dependencies_once() {
    fn nested(info: &ppt_msgs::TypeInfo) -> Vec<String> {
        let pkg = info.ros_type.split('/').next().unwrap_or_default();
        info.fields
            .iter()
            .map(|f| f.msg_type.split('[').next().unwrap_or_default())
            .filter(|t| t.starts_with(|c: char| c.is_ascii_uppercase()) || t.contains('/'))
            .map(|t| {
                if t.contains('/') {
                    t.to_string()
                } else {
                    format!("{pkg}/{t}")
                }
            })
            .collect()
    }
    for info in registry::all() {
        let mut closure = BTreeSet::new();
        let mut stack = nested(info);
        while let Some(dep) = stack.pop() {
            if closure.insert(dep.clone()) {
                let (p, t) = dep.split_once('/').expect("pkg/Type");
                let dep_info =
                    registry::lookup(&format!("{p}/msg/{t}")).expect("dependency registered");
                stack.extend(nested(&dep_info));
            }
        }
        let listed = sections(info.definition);
        let unique: BTreeSet<String> = listed.iter().map(|s| s.to_string()).collect();
        assert_eq!(
            unique.len(),
            listed.len(),
            "{} lists a dependency twice",
            info.ros_type
        );
        assert_eq!(unique, closure, "{}", info.ros_type);
    }
}

#[test]
fn names_follow_ros2_conventions() {
    assert_eq!(
        Detection3DArray::ROS_TYPE,
        "vision_msgs/msg/Detection3DArray"
    );
    assert_eq!(
        Detection3DArray::dds_type_name(),
        "vision_msgs::msg::dds_::Detection3DArray_"
    );
    for info in registry::all() {
        let (pkg, rest) = info.ros_type.split_once("/msg/").expect("pkg/msg/Type");
        assert_eq!(info.dds_type_name, format!("{pkg}::msg::dds_::{rest}_"));
    }
    assert_eq!(registry::lookup("sensor_msgs/msg/PointCloud2"), None);
    assert_eq!(registry::lookup("std_msgs/Header"), None);
}

#[test]
fn constants_and_defaults_come_from_the_msg_files() {
    assert_eq!(ObjectClassification::PEDESTRIAN, 7u8);
    assert_eq!(ObjectClassification::UNDER_DRIVABLE, 11u8);
    assert_eq!(Shape::POLYGON, 2u8);
    assert_eq!(DetectedObjectKinematics::SIGN_UNKNOWN, 1u8);
    assert_eq!(PredictedTrafficLightState::INFORMATION_SOURCE_V2N, "V2N");
    let q = Quaternion::default();
    assert_eq!((q.x, q.y, q.z, q.w), (0.0, 0.0, 0.0, 1.0));
    let p = PoseWithCovariance::default();
    assert_eq!(p.covariance, [0.0; 36]);
    assert_eq!(p.pose.orientation.w, 1.0);
    let shape = Shape::default();
    assert_eq!(shape.r#type, Shape::BOUNDING_BOX);
}
