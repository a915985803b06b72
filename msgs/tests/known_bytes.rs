//! Hand-computed XCDR1 little-endian byte vectors for `std_msgs/Header` and
//! `vision_msgs/Detection3DArray`. Offsets in the comments are relative to the end of the
//! 4-byte encapsulation header, which is where CDR alignment is counted from.

use ppt_msgs::builtin_interfaces::Time;
use ppt_msgs::geometry_msgs::{Point, Pose, PoseWithCovariance, Quaternion, Vector3};
use ppt_msgs::std_msgs::Header;
use ppt_msgs::vision_msgs::{
    BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose,
};
use ppt_msgs::{cdr, std_msgs};

#[test]
fn header_bytes_match_hand_computed_layout() {
    let header = Header {
        stamp: Time {
            sec: 0x1234_5678,
            nanosec: 500_000_000, // 0x1DCD6500
        },
        frame_id: "map".to_string(),
    };
    #[rustfmt::skip]
    let expected: &[u8] = &[
        0x00, 0x01, 0x00, 0x00, // encapsulation: CDR_LE, options 0
        0x78, 0x56, 0x34, 0x12, // @0  stamp.sec     i32 0x12345678
        0x00, 0x65, 0xCD, 0x1D, // @4  stamp.nanosec u32 500000000
        0x04, 0x00, 0x00, 0x00, // @8  frame_id length 4 (3 chars + NUL)
        b'm', b'a', b'p', 0x00, // @12 "map\0"
    ];
    let bytes = cdr::to_bytes(&header).expect("encode");
    assert_eq!(bytes, expected);
    assert_eq!(cdr::from_bytes::<Header>(expected).expect("decode"), header);
}

/// Little-endian bytes of an f64, to keep the table below readable.
fn f64le(v: f64) -> [u8; 8] {
    v.to_le_bytes()
}

#[test]
fn detection3d_array_bytes_match_hand_computed_layout() {
    let pose = Pose {
        position: Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        },
        orientation: Quaternion::default(), // (0, 0, 0, 1)
    };
    let mut covariance = [0.0; 36];
    covariance[0] = 0.25;
    let msg = Detection3DArray {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "lidar".to_string(),
        },
        detections: vec![Detection3D {
            header: Header {
                stamp: Time { sec: 3, nanosec: 4 },
                frame_id: String::new(),
            },
            results: vec![ObjectHypothesisWithPose {
                hypothesis: ObjectHypothesis {
                    class_id: "car".to_string(),
                    score: 0.5,
                },
                pose: PoseWithCovariance {
                    pose: pose.clone(),
                    covariance,
                },
            }],
            bbox: BoundingBox3D {
                center: pose,
                size: Vector3 {
                    x: 4.0,
                    y: 2.0,
                    z: 1.5,
                },
            },
            id: "7".to_string(),
        }],
    };

    let mut expected: Vec<u8> = vec![0x00, 0x01, 0x00, 0x00]; // encapsulation CDR_LE
    #[rustfmt::skip]
    expected.extend_from_slice(&[
        0x01, 0x00, 0x00, 0x00,             // @0  header.stamp.sec = 1
        0x02, 0x00, 0x00, 0x00,             // @4  header.stamp.nanosec = 2
        0x06, 0x00, 0x00, 0x00,             // @8  header.frame_id length 6
        b'l', b'i', b'd', b'a', b'r', 0x00, // @12 "lidar\0"
        0x00, 0x00,                         // @18 padding to 4 for the sequence count
        0x01, 0x00, 0x00, 0x00,             // @20 detections.len() = 1
        0x03, 0x00, 0x00, 0x00,             // @24 detections[0].header.stamp.sec = 3
        0x04, 0x00, 0x00, 0x00,             // @28 .stamp.nanosec = 4
        0x01, 0x00, 0x00, 0x00,             // @32 .frame_id length 1 (empty string)
        0x00,                               // @36 "\0"
        0x00, 0x00, 0x00,                   // @37 padding to 4
        0x01, 0x00, 0x00, 0x00,             // @40 results.len() = 1
        0x04, 0x00, 0x00, 0x00,             // @44 hypothesis.class_id length 4
        b'c', b'a', b'r', 0x00,             // @48 "car\0"
        0x00, 0x00, 0x00, 0x00,             // @52 padding to 8 for the f64
    ]);
    expected.extend_from_slice(&[0, 0, 0, 0, 0, 0, 0xE0, 0x3F]); // @56 score = 0.5
                                                                 // @64 results[0].pose.pose: position (1, 2, 3), orientation (0, 0, 0, 1)
    for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
        expected.extend_from_slice(&f64le(v));
    }
    // @120 covariance: 36 f64 without a count (fixed array), first element 0.25
    expected.extend_from_slice(&[0, 0, 0, 0, 0, 0, 0xD0, 0x3F]);
    expected.extend_from_slice(&[0u8; 35 * 8]);
    // @408 bbox.center (same pose), @464 bbox.size (4, 2, 1.5)
    for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 4.0, 2.0, 1.5] {
        expected.extend_from_slice(&f64le(v));
    }
    #[rustfmt::skip]
    expected.extend_from_slice(&[
        0x02, 0x00, 0x00, 0x00, // @488 id length 2
        b'7', 0x00,             // @492 "7\0" — body ends at 494, no trailing padding
    ]);
    assert_eq!(expected.len(), 4 + 494);
    assert_eq!(&expected[4 + 464..4 + 472], &f64le(4.0));

    let bytes = cdr::to_bytes(&msg).expect("encode");
    assert_eq!(bytes, expected);
    assert_eq!(
        cdr::from_bytes::<Detection3DArray>(&expected).expect("decode"),
        msg
    );
}

#[test]
fn empty_message_is_one_byte_like_rosidl() {
    let bytes = cdr::to_bytes(&std_msgs::Empty::default()).expect("encode");
    assert_eq!(bytes, [0x00, 0x01, 0x00, 0x00, 0x00]);
}

#[test]
fn big_endian_payload_decodes() {
    #[rustfmt::skip]
    let be: &[u8] = &[
        0x00, 0x00, 0x00, 0x00, // encapsulation: CDR_BE
        0x00, 0x00, 0x00, 0x07, // sec 7
        0x00, 0x00, 0x00, 0x09, // nanosec 9
        0x00, 0x00, 0x00, 0x02, // frame_id length 2
        b'a', 0x00,
    ];
    let header: Header = cdr::from_bytes(be).expect("decode");
    assert_eq!(header.stamp, Time { sec: 7, nanosec: 9 });
    assert_eq!(header.frame_id, "a");
}
