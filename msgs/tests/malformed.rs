//! Malformed CDR payloads must give `CdrError`: no panic, no large allocation.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use ppt_msgs::cdr::{self, CdrError};
use ppt_msgs::std_msgs::{Bool, Float64MultiArray, Header};
use ppt_msgs::vision_msgs::Detection3DArray;

/// Records the largest single allocation, to prove lengths are not trusted blindly.
struct MaxAlloc;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for MaxAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: MaxAlloc = MaxAlloc;

fn decode_err<T: serde::de::DeserializeOwned + std::fmt::Debug>(bytes: &[u8]) -> CdrError {
    match cdr::from_bytes::<T>(bytes) {
        Err(e) => e,
        Ok(v) => panic!("malformed payload decoded as {v:?}"),
    }
}

#[test]
fn payload_shorter_than_header_is_rejected() {
    for len in 0..4 {
        let err = decode_err::<Header>(&[0, 1, 0, 0][..len]);
        assert!(
            matches!(err, CdrError::TooShort { len: l } if l == len),
            "{err}"
        );
    }
}

#[test]
fn non_plain_cdr_encapsulations_are_rejected() {
    // PL_CDR_LE, CDR2_LE (XCDR2), D_CDR2_LE.
    for kind in [0x0003u16, 0x0007, 0x0009] {
        let [a, b] = kind.to_be_bytes();
        let err = decode_err::<Bool>(&[a, b, 0, 0, 1]);
        assert!(
            matches!(err, CdrError::UnsupportedEncapsulation { kind: k } if k == kind),
            "{err}"
        );
    }
}

#[test]
fn any_options_value_and_trailing_padding_are_accepted() {
    let msg = Bool { data: true };
    for options in [[0u8, 0], [0, 3], [0xAB, 0xCD]] {
        let bytes = [0, 1, options[0], options[1], 1, 0, 0, 0];
        assert_eq!(cdr::from_bytes::<Bool>(&bytes).expect("decode"), msg);
    }
}

#[test]
fn bool_other_than_zero_or_one_is_rejected() {
    let err = decode_err::<Bool>(&[0, 1, 0, 0, 2]);
    assert!(matches!(err, CdrError::Decode { .. }), "{err}");
    assert!(
        err.to_string().contains("Bool"),
        "error names the type: {err}"
    );
}

#[test]
fn string_length_past_end_is_rejected() {
    // frame_id claims 0xFFFFFFFF bytes but only 4 follow.
    let bytes = [
        0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, b'a', b'b', b'c', 0,
    ];
    LARGEST.store(0, Ordering::Relaxed);
    let err = decode_err::<Header>(&bytes);
    assert!(matches!(err, CdrError::Decode { .. }), "{err}");
    assert!(LARGEST.load(Ordering::Relaxed) < 1 << 16);
}

#[test]
fn invalid_utf8_string_is_rejected() {
    let bytes = [
        0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, 0xC3, 0x28, 0,
    ];
    let err = decode_err::<Header>(&bytes);
    assert!(err.to_string().to_lowercase().contains("utf"), "{err}");
}

#[test]
fn huge_sequence_counts_fail_without_huge_allocation() {
    // Float64MultiArray: layout.dim = [] , layout.data_offset = 0, data count = u32::MAX.
    let f64_seq = [
        0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0, 0, 0, 0,
    ];
    // Detection3DArray: empty header, detections count = u32::MAX, then one partial element.
    let det_seq = [
        0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 9, 9,
    ];
    LARGEST.store(0, Ordering::Relaxed);
    let started = std::time::Instant::now();
    assert!(matches!(
        decode_err::<Float64MultiArray>(&f64_seq),
        CdrError::Decode { .. }
    ));
    assert!(matches!(
        decode_err::<Detection3DArray>(&det_seq),
        CdrError::Decode { .. }
    ));
    assert!(started.elapsed().as_secs() < 1);
    let largest = LARGEST.load(Ordering::Relaxed);
    assert!(largest < 1 << 16, "largest allocation {largest} bytes");
}

#[test]
fn random_corruptions_never_panic() {
    // Deterministic xorshift so the test is reproducible; flips bytes of a valid payload.
    let valid = cdr::to_bytes(&Detection3DArray {
        header: Header {
            frame_id: "lidar_top".into(),
            ..Header::default()
        },
        detections: vec![Default::default(); 3],
    })
    .expect("encode");
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    LARGEST.store(0, Ordering::Relaxed);
    for _ in 0..2000 {
        let mut bytes = valid.clone();
        for _ in 0..1 + next() % 4 {
            let i = (next() as usize) % bytes.len();
            bytes[i] = next() as u8;
        }
        // Either outcome is fine; it must simply return.
        let _ = cdr::from_bytes::<Detection3DArray>(&bytes);
    }
    assert!(LARGEST.load(Ordering::Relaxed) < 1 << 20);
}
