//! Topics carried as raw CDR payloads. The node decodes with `ppt_msgs::cdr` itself, so a
//! malformed payload is counted and dropped by the node (not swallowed by the middleware),
//! and `ppt play`/recording pass bag bytes through without knowing the type.

use bytes::Bytes;
use ppt_msgs::cdr::HEADER_LEN;
use rustdds::no_key::{Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::RepresentationIdentifier;

/// A serialized message: the 4-byte encapsulation header followed by the CDR body, exactly as
/// rosbag2 stores it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawCdr(pub Vec<u8>);

/// Why a payload cannot be sent.
#[derive(Debug, thiserror::Error)]
pub enum RawError {
    /// The payload is not little-endian plain CDR with a header.
    #[error("payload of {len} bytes does not start with the little-endian CDR header 00 01")]
    NotCdrLe {
        /// Payload length.
        len: usize,
    },
}

/// The adapter that moves [`RawCdr`] in and out of RustDDS.
pub struct RawAdapter;

impl SerializerAdapter<RawCdr> for RawAdapter {
    type Error = RawError;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(value: &RawCdr) -> Result<Bytes, RawError> {
        match value.0.get(..2) {
            Some([0x00, 0x01]) => Ok(Bytes::copy_from_slice(
                value.0.get(HEADER_LEN..).unwrap_or_default(),
            )),
            _ => Err(RawError::NotCdrLe { len: value.0.len() }),
        }
    }
}

impl DeserializerAdapter<RawCdr> for RawAdapter {
    type Error = RawError;
    type Decoded = RawCdr;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[
            RepresentationIdentifier::CDR_LE,
            RepresentationIdentifier::CDR_BE,
        ]
    }

    fn transform_decoded(decoded: RawCdr) -> RawCdr {
        decoded
    }
}

/// Re-attaches the encapsulation header RustDDS strips.
#[derive(Clone, Copy)]
pub struct RawDecoder;

impl<'de> Decode<'de, RawCdr> for RawDecoder {
    type Error = RawError;

    fn decode_bytes(
        self,
        input_bytes: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<RawCdr, RawError> {
        let mut out = Vec::with_capacity(HEADER_LEN + input_bytes.len());
        out.extend_from_slice(&encoding.to_bytes());
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(input_bytes);
        Ok(RawCdr(out))
    }
}

impl DefaultDecoder<RawCdr> for RawAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

#[cfg(test)]
mod tests {
    use super::*;
    use ppt_msgs::std_msgs::Header;

    #[test]
    fn round_trip_keeps_the_rosbag_bytes() {
        let h = Header {
            frame_id: "map".into(),
            ..Default::default()
        };
        let bytes = ppt_msgs::cdr::to_bytes(&h).unwrap();
        let body = RawAdapter::to_bytes(&RawCdr(bytes.clone())).unwrap();
        assert_eq!(&body[..], &bytes[HEADER_LEN..]);
        let back = RawDecoder
            .decode_bytes(&body, RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(back.0, bytes);
        assert!(RawAdapter::to_bytes(&RawCdr(vec![0, 0, 0, 0])).is_err());
        assert!(RawAdapter::to_bytes(&RawCdr(vec![0])).is_err());
    }
}
