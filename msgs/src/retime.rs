//! Shifting every `builtin_interfaces/Time` of an encoded message in place, without decoding it
//! into its Rust type: the walk follows the [`TypeInfo::fields`] of the type and of every type
//! nested in it (resolved through the [`registry`](crate::registry)), with plain-CDR alignment.
//!
//! `ppt play --loop` uses it to move each repetition of a bag forward in time (header stamps,
//! transform stamps, anything typed `builtin_interfaces/Time`), so that consumers never see time
//! go backwards. `builtin_interfaces/Duration` is a span, not a moment, and is left alone.

use crate::{registry, TypeInfo};

/// Nanoseconds per second.
const NS: i64 = 1_000_000_000;

/// Why a payload could not be walked.
#[derive(Debug, thiserror::Error)]
pub enum RetimeError {
    /// The payload ends before the field that the type says comes next.
    #[error("{ros_type}: payload ends at byte {len} inside field {field}")]
    Truncated {
        /// Type whose field was being read.
        ros_type: &'static str,
        /// The field.
        field: &'static str,
        /// Payload length in bytes.
        len: usize,
    },
    /// The payload is not plain CDR.
    #[error("not a plain CDR payload (encapsulation {0:#06x})")]
    Encapsulation(u16),
    /// A field names a type this crate does not define.
    #[error("{ros_type}: field type {field_type} is not a known message type")]
    UnknownType {
        /// Type whose field it is.
        ros_type: &'static str,
        /// The field's type as written in the `.msg` file.
        field_type: &'static str,
    },
    /// The shifted time does not fit `int32` seconds.
    #[error("shifting a time of {sec} s by {offset_ns} ns leaves the int32 range")]
    OutOfRange {
        /// Seconds of the time before the shift.
        sec: i32,
        /// The shift.
        offset_ns: i64,
    },
}

/// Adds `offset_ns` to every `builtin_interfaces/Time` in `payload` (a CDR message of type
/// `info`, encapsulation header included) and returns how many were shifted. Trailing bytes
/// after the message are ignored, as the decoder ignores them.
pub fn shift_times(
    info: &TypeInfo,
    payload: &mut [u8],
    offset_ns: i64,
) -> Result<usize, RetimeError> {
    let [k0, k1, _, _, ..] = *payload else {
        return Err(RetimeError::Truncated {
            ros_type: info.ros_type,
            field: "(encapsulation header)",
            len: payload.len(),
        });
    };
    let little = match u16::from_be_bytes([k0, k1]) {
        0x0001 => true,
        0x0000 => false,
        other => return Err(RetimeError::Encapsulation(other)),
    };
    let mut walk = Walk {
        buf: payload,
        pos: crate::cdr::HEADER_LEN,
        little,
        offset_ns,
        shifted: 0,
    };
    walk.message(info, 0)?;
    Ok(walk.shifted)
}

/// Nesting deeper than this is refused (no shipped message comes near; a cycle cannot occur
/// in `.msg` files, but the walk does not rely on that).
const MAX_DEPTH: usize = 32;

struct Walk<'a> {
    buf: &'a mut [u8],
    pos: usize,
    little: bool,
    offset_ns: i64,
    shifted: usize,
}

/// What one element of a field is, as far as the walk cares.
enum Element {
    /// A fixed-size primitive of this many bytes (aligned to its size).
    Primitive(usize),
    /// A CDR string: a `uint32` length, then that many bytes.
    String,
    /// `builtin_interfaces/Time`, the one type that is rewritten.
    Time,
    /// A nested message.
    Message(TypeInfo),
}

impl Element {
    /// The element type `base` of a field of `parent` (whose package is `package`).
    fn of(base: &'static str, package: &str, parent: &TypeInfo) -> Result<Self, RetimeError> {
        Ok(match base {
            "bool" | "byte" | "char" | "int8" | "uint8" => Self::Primitive(1),
            "int16" | "uint16" => Self::Primitive(2),
            "int32" | "uint32" | "float32" => Self::Primitive(4),
            "int64" | "uint64" | "float64" => Self::Primitive(8),
            _ if base == "string" || base.starts_with("string<=") => Self::String,
            "builtin_interfaces/Time" => Self::Time,
            _ => {
                let name = match base.split_once('/') {
                    Some((pkg, ty)) => format!("{pkg}/msg/{ty}"),
                    None if base == "Header" => "std_msgs/msg/Header".to_string(),
                    None => format!("{package}/msg/{base}"),
                };
                Self::Message(registry::lookup(&name).ok_or(RetimeError::UnknownType {
                    ros_type: parent.ros_type,
                    field_type: base,
                })?)
            }
        })
    }
}

/// How many values a field holds.
enum Count {
    One,
    Fixed(usize),
    Sequence,
}

impl Walk<'_> {
    fn message(&mut self, info: &TypeInfo, depth: usize) -> Result<(), RetimeError> {
        if depth > MAX_DEPTH {
            return Err(RetimeError::UnknownType {
                ros_type: info.ros_type,
                field_type: "(nested too deep)",
            });
        }
        if info.fields.is_empty() {
            // rosidl's `structure_needs_at_least_one_member`.
            return self.skip(1, info, "structure_needs_at_least_one_member");
        }
        let package = info.ros_type.split('/').next().unwrap_or("");
        for field in info.fields {
            let (base, count) = split_array(field.msg_type);
            let n = match count {
                Count::One => 1,
                Count::Fixed(n) => n,
                Count::Sequence => self.u32(info, field.name)? as usize,
            };
            // The element type is resolved once per field, not once per element.
            match Element::of(base, package, info)? {
                // Primitive elements are contiguous after the first one's alignment (an empty
                // sequence has none, and no padding).
                Element::Primitive(size) if n > 0 => {
                    self.align(size);
                    let bytes = n.saturating_mul(size);
                    self.skip(bytes, info, field.name)?;
                }
                Element::Primitive(_) => {}
                Element::String => {
                    for _ in 0..n {
                        let len = self.u32(info, field.name)? as usize;
                        self.skip(len, info, field.name)?;
                    }
                }
                Element::Time => {
                    for _ in 0..n {
                        self.time(info, field.name)?;
                    }
                }
                Element::Message(nested) => {
                    for _ in 0..n {
                        self.message(&nested, depth + 1)?;
                    }
                }
            }
        }
        Ok(())
    }

    fn align(&mut self, size: usize) {
        let body = self.pos - crate::cdr::HEADER_LEN;
        self.pos += (size - body % size) % size;
    }

    fn skip(
        &mut self,
        n: usize,
        parent: &TypeInfo,
        field: &'static str,
    ) -> Result<(), RetimeError> {
        match self.pos.checked_add(n) {
            Some(end) if end <= self.buf.len() => {
                self.pos = end;
                Ok(())
            }
            _ => Err(RetimeError::Truncated {
                ros_type: parent.ros_type,
                field,
                len: self.buf.len(),
            }),
        }
    }

    fn bytes4(&mut self, parent: &TypeInfo, field: &'static str) -> Result<usize, RetimeError> {
        self.align(4);
        let at = self.pos;
        self.skip(4, parent, field)?;
        Ok(at)
    }

    fn u32(&mut self, parent: &TypeInfo, field: &'static str) -> Result<u32, RetimeError> {
        let at = self.bytes4(parent, field)?;
        Ok(self.read(at))
    }

    fn read(&self, at: usize) -> u32 {
        let b = [
            self.buf[at],
            self.buf[at + 1],
            self.buf[at + 2],
            self.buf[at + 3],
        ];
        if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        }
    }

    fn write(&mut self, at: usize, v: u32) {
        let b = if self.little {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        self.buf[at..at + 4].copy_from_slice(&b);
    }

    fn time(&mut self, parent: &TypeInfo, field: &'static str) -> Result<(), RetimeError> {
        let sec_at = self.bytes4(parent, field)?;
        let nsec_at = self.bytes4(parent, field)?;
        self.shifted += 1;
        if self.offset_ns == 0 {
            // Leaves even a non-normalised time (nanosec of a second or more) as it was.
            return Ok(());
        }
        let sec = self.read(sec_at) as i32;
        let nsec = self.read(nsec_at);
        let total = (sec as i64) * NS + nsec as i64 + self.offset_ns;
        let new_sec = i32::try_from(total.div_euclid(NS)).map_err(|_| RetimeError::OutOfRange {
            sec,
            offset_ns: self.offset_ns,
        })?;
        self.write(sec_at, new_sec as u32);
        self.write(nsec_at, total.rem_euclid(NS) as u32);
        Ok(())
    }
}

/// `T`, `T[N]`, `T[]` or `T[<=N]` as the element type and how many there are.
fn split_array(msg_type: &'static str) -> (&'static str, Count) {
    let Some((base, rest)) = msg_type.split_once('[') else {
        return (msg_type, Count::One);
    };
    let inner = rest.trim_end_matches(']');
    match inner.parse::<usize>() {
        Ok(n) => (base, Count::Fixed(n)),
        Err(_) => (base, Count::Sequence),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::builtin_interfaces::Time;
    use crate::std_msgs::Header;
    use crate::{cdr, RosMessage};

    fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
        Header {
            stamp: Time { sec, nanosec },
            frame_id: frame.into(),
        }
    }

    #[test]
    fn shifts_every_stamp_of_nested_sequences() {
        use crate::geometry_msgs::TransformStamped;
        use crate::tf2_msgs::TFMessage;
        let msg = TFMessage {
            transforms: (0..3)
                .map(|i| TransformStamped {
                    header: header(10 + i, 900_000_000, "map"),
                    child_frame_id: "x".repeat(i as usize),
                    ..Default::default()
                })
                .collect(),
        };
        let mut bytes = cdr::to_bytes(&msg).unwrap();
        let n = shift_times(&TFMessage::INFO, &mut bytes, 1_200_000_000).unwrap();
        assert_eq!(n, 3);
        let back: TFMessage = cdr::from_bytes(&bytes).unwrap();
        for (i, t) in back.transforms.iter().enumerate() {
            assert_eq!(
                t.header.stamp,
                Time {
                    sec: 12 + i as i32,
                    nanosec: 100_000_000
                }
            );
            assert_eq!(t.child_frame_id, "x".repeat(i));
        }
    }

    #[test]
    fn shifts_detections_and_tracks_as_their_decoders_read_them() {
        use crate::autoware_perception_msgs::{TrackedObject, TrackedObjects};
        use crate::vision_msgs::{Detection3D, Detection3DArray};
        let det = Detection3DArray {
            header: header(5, 1, "base_link"),
            detections: (0..4)
                .map(|i| Detection3D {
                    header: header(5, i, "base_link"),
                    id: format!("d{i}"),
                    ..Default::default()
                })
                .collect(),
        };
        let mut bytes = cdr::to_bytes(&det).unwrap();
        assert_eq!(
            shift_times(&Detection3DArray::INFO, &mut bytes, -3).unwrap(),
            5
        );
        let back: Detection3DArray = cdr::from_bytes(&bytes).unwrap();
        assert_eq!(
            back.header.stamp,
            Time {
                sec: 4,
                nanosec: 999_999_998
            }
        );
        let mut want = det.clone();
        want.header.stamp = back.header.stamp.clone();
        for (d, b) in want.detections.iter_mut().zip(&back.detections) {
            let ns = 5 * NS + d.header.stamp.nanosec as i64 - 3;
            d.header.stamp = Time {
                sec: ns.div_euclid(NS) as i32,
                nanosec: ns.rem_euclid(NS) as u32,
            };
            assert_eq!(d, b);
        }

        let tracks = TrackedObjects {
            header: header(7, 0, "map"),
            objects: vec![TrackedObject::default(); 2],
        };
        let mut bytes = cdr::to_bytes(&tracks).unwrap();
        let before = bytes.clone();
        assert_eq!(
            shift_times(&TrackedObjects::INFO, &mut bytes, 0).unwrap(),
            1
        );
        assert_eq!(bytes, before, "a zero shift changes nothing");
    }

    #[test]
    fn truncated_and_foreign_payloads_are_errors() {
        let mut bytes = cdr::to_bytes(&header(1, 2, "map")).unwrap();
        let cut = bytes.len() - 2;
        assert!(matches!(
            shift_times(&Header::INFO, &mut bytes[..cut], 5),
            Err(RetimeError::Truncated { .. })
        ));
        bytes[1] = 0x07;
        assert!(matches!(
            shift_times(&Header::INFO, &mut bytes, 5),
            Err(RetimeError::Encapsulation(7))
        ));
        let mut near_end = cdr::to_bytes(&header(i32::MAX, 0, "")).unwrap();
        assert!(matches!(
            shift_times(&Header::INFO, &mut near_end, NS),
            Err(RetimeError::OutOfRange { .. })
        ));
        // A huge sequence count is refused at the first missing byte, without looping on it.
        let mut tf = cdr::to_bytes(&crate::tf2_msgs::TFMessage::default()).unwrap();
        tf[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(shift_times(&crate::tf2_msgs::TFMessage::INFO, &mut tf, 1).is_err());
    }
}
