//! XCDR1 (plain CDR) encoding of messages with the 4-byte encapsulation header, as ROS 2
//! DDS middlewares and rosbag2 store it.
//!
//! Alignment is relative to the end of the header; strings are `u32` length including the
//! NUL, the bytes, and the NUL; sequences are a `u32` count then the elements; fixed arrays
//! have no count; `bool` is one byte. Encoding writes no trailing padding (like rosbag2's
//! recorded bytes and the `rosbags` Python `serialize_cdr`); decoding accepts any trailing
//! bytes (Fast-DDS/Cyclone pad to a multiple of 4) and any options value.

use byteorder::{BigEndian, LittleEndian};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// Encapsulation header of little-endian plain CDR with options zero.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Length of the encapsulation header that precedes the CDR body.
pub const HEADER_LEN: usize = 4;

/// Encapsulation identifier of big-endian plain CDR.
const CDR_BE: u16 = 0x0000;
/// Encapsulation identifier of little-endian plain CDR.
const CDR_LE: u16 = 0x0001;

/// Why a message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// The payload cannot even hold the encapsulation header.
    #[error("CDR payload of {len} bytes is shorter than the 4-byte encapsulation header")]
    TooShort {
        /// Payload length in bytes.
        len: usize,
    },
    /// The encapsulation is not plain CDR (e.g. XCDR2 or parameter-list CDR).
    #[error(
        "unsupported CDR encapsulation {kind:#06x}: only plain CDR (0x0000/0x0001) is supported"
    )]
    UnsupportedEncapsulation {
        /// The encapsulation identifier found in the first two bytes.
        kind: u16,
    },
    /// Serialising a value failed (e.g. a sequence whose length is unknown).
    #[error("encoding {type_name} as CDR failed: {source}")]
    Encode {
        /// Rust type being encoded.
        type_name: &'static str,
        /// Underlying serializer error.
        source: cdr_encoding::Error,
    },
    /// The payload does not hold a valid value of the type (truncated, bad length,
    /// invalid UTF-8, bad bool, ...).
    #[error("decoding {type_name} from {len}-byte CDR payload failed: {source}")]
    Decode {
        /// Rust type being decoded.
        type_name: &'static str,
        /// Payload length in bytes, header included.
        len: usize,
        /// Underlying deserializer error.
        source: cdr_encoding::Error,
    },
}

/// Encodes `value` as little-endian CDR with the `00 01 00 00` header and no trailing padding.
pub fn to_bytes<T: Serialize>(value: &T) -> Result<Vec<u8>, CdrError> {
    to_bytes_with_capacity(value, 64)
}

/// [`to_bytes`] into a buffer allocated with room for `capacity` bytes: a publisher that passes
/// the size of its last message encodes a megabyte-sized one without growing the buffer a
/// dozen times (and copying it each time).
pub fn to_bytes_with_capacity<T: Serialize>(
    value: &T,
    capacity: usize,
) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(capacity.max(HEADER_LEN));
    out.extend_from_slice(&CDR_LE_HEADER);
    // The serializer counts alignment from its own first byte, i.e. from the end of the header.
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut out, value).map_err(|source| {
        CdrError::Encode {
            type_name: std::any::type_name::<T>(),
            source,
        }
    })?;
    Ok(out)
}

/// Decodes a CDR payload (header included), little- or big-endian, ignoring trailing padding.
///
/// Sequence and string lengths are only trusted as far as the remaining bytes go: elements
/// are read one by one and a length past the end fails with [`CdrError::Decode`], so a
/// malformed payload can never make this allocate more than a small multiple of its size.
pub fn from_bytes<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CdrError> {
    let [k0, k1, _opt0, _opt1, body @ ..] = bytes else {
        return Err(CdrError::TooShort { len: bytes.len() });
    };
    let kind = u16::from_be_bytes([*k0, *k1]);
    let decoded = match kind {
        CDR_LE => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        CDR_BE => cdr_encoding::from_bytes::<T, BigEndian>(body),
        other => return Err(CdrError::UnsupportedEncapsulation { kind: other }),
    };
    decoded
        .map(|(value, _consumed)| value)
        .map_err(|source| CdrError::Decode {
            type_name: std::any::type_name::<T>(),
            len: bytes.len(),
            source,
        })
}
