//! Every generated type survives CDR encode → decode → encode with non-default values,
//! tolerates trailing padding and any options bytes, and rejects every truncation.

#[path = "support/sampler.rs"]
mod sampler;

use ppt_msgs::{cdr, registry, RosMessage};

/// Checks one type; returns its ROS name so the caller can count coverage.
fn roundtrip<T: RosMessage>() -> &'static str {
    let value: T = sampler::sample();
    assert_ne!(
        value,
        T::default(),
        "{}: sample must differ from default",
        T::ROS_TYPE
    );

    let bytes = cdr::to_bytes(&value).expect("encode");
    assert_eq!(&bytes[..4], &cdr::CDR_LE_HEADER, "{}", T::ROS_TYPE);
    let decoded: T = cdr::from_bytes(&bytes).expect("decode");
    assert_eq!(decoded, value, "{}", T::ROS_TYPE);
    assert_eq!(
        cdr::to_bytes(&decoded).expect("re-encode"),
        bytes,
        "{}",
        T::ROS_TYPE
    );

    // Fast-DDS style: payload padded to a multiple of 4, options = padding count.
    let pad = (4 - bytes.len() % 4) % 4;
    let mut padded = bytes.clone();
    padded[3] = pad as u8;
    padded.extend(std::iter::repeat_n(0u8, pad + 4));
    assert_eq!(
        cdr::from_bytes::<T>(&padded).expect("padded"),
        value,
        "{}",
        T::ROS_TYPE
    );

    // The last byte of a CDR body always belongs to a field, so every strict prefix is invalid.
    let step = (bytes.len() / 256).max(1);
    for cut in (0..bytes.len()).step_by(step) {
        assert!(
            cdr::from_bytes::<T>(&bytes[..cut]).is_err(),
            "{}: prefix of {cut}/{} bytes decoded",
            T::ROS_TYPE,
            bytes.len()
        );
    }
    // The time walk of `ppt play --loop` agrees with the encoder on the layout: it walks the
    // whole message (every strict prefix is too short for it), and a zero shift changes nothing.
    let mut walked = bytes.clone();
    ppt_msgs::retime::shift_times(&T::INFO, &mut walked, 0)
        .unwrap_or_else(|e| panic!("{}: {e}", T::ROS_TYPE));
    assert_eq!(walked, bytes, "{}", T::ROS_TYPE);
    for cut in (0..bytes.len()).step_by(step).chain([bytes.len() - 1]) {
        let mut prefix = bytes[..cut].to_vec();
        assert!(
            ppt_msgs::retime::shift_times(&T::INFO, &mut prefix, 0).is_err(),
            "{}: the time walk accepted a prefix of {cut}/{} bytes",
            T::ROS_TYPE,
            bytes.len()
        );
    }
    let info = registry::lookup(T::ROS_TYPE).expect("registered");
    assert_eq!(info, T::INFO);
    T::ROS_TYPE
}

#[test]
fn every_generated_type_roundtrips_through_cdr() {
    let mut visited = Vec::new();
    macro_rules! check {
        ($t:ty) => {
            visited.push(roundtrip::<$t>());
        };
    }
    ppt_msgs::for_each_message!(check);
    let registered: Vec<&str> = registry::all().iter().map(|i| i.ros_type).collect();
    assert_eq!(visited, registered);
    assert!(visited.len() > 100, "only {} types", visited.len());
}
