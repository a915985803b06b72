//! Decoding of MCAP records shared by the index scan and the message iterator: reading one
//! chunk record from disk and walking the records inside it.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use mcap::records::{op, Record};

use crate::error::{BagError, Result};

/// Where a chunk record lives and what it holds, as known from the summary or a linear scan.
#[derive(Debug, Clone)]
pub(crate) struct ChunkRef {
    /// Offset of the record's opcode byte.
    pub offset: u64,
    /// Whole record length including the 9-byte opcode/length prefix.
    pub length: u64,
    /// Earliest message log time inside.
    pub start: u64,
    /// Latest message log time inside.
    pub end: u64,
    /// Channels with messages inside, when known (`None`: unknown, must be read).
    pub channels: Option<std::collections::BTreeSet<u16>>,
    /// Decompressed size according to the (CRC-checked) summary, when there is one.
    pub uncompressed_size: Option<u64>,
}

/// Largest decompressed chunk accepted from a file without a summary to vouch for it.
const MAX_UNINDEXED_CHUNK: u64 = 1 << 30;

/// zstd cannot expand data by more than this factor (RLE blocks: 128 KiB from 4 bytes).
const MAX_EXPANSION: u64 = 1 << 15;

/// A message decoded from a chunk, before it is attached to its topic.
#[derive(Debug, Clone)]
pub(crate) struct DecodedMessage {
    pub channel: u16,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// Schema and channel records found inside chunks (rosbag2 and `mcap` writers put them there).
pub(crate) enum Definition {
    Schema {
        id: u16,
        name: String,
        encoding: String,
        data: Vec<u8>,
    },
    Channel(mcap::records::Channel),
}

/// Reads the raw bytes of the record at `chunk.offset` and checks that it is a chunk.
pub(crate) fn read_chunk_record(file: &mut File, path: &Path, chunk: &ChunkRef) -> Result<Vec<u8>> {
    let corrupt = |reason: String| BagError::Corrupt {
        path: path.to_path_buf(),
        offset: chunk.offset,
        reason,
    };
    let len = usize::try_from(chunk.length).map_err(|_| corrupt("chunk too large".into()))?;
    if len < 9 {
        return Err(corrupt(format!("chunk record length {len} is too short")));
    }
    file.seek(SeekFrom::Start(chunk.offset))
        .map_err(BagError::io(path))?;
    let mut buf = vec![0u8; len];
    file.read_exact(&mut buf).map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            BagError::Truncated {
                path: path.to_path_buf(),
                offset: chunk.offset,
                reason: "chunk record extends past the end of the file".into(),
            }
        } else {
            BagError::Io {
                path: path.to_path_buf(),
                source: e,
            }
        }
    })?;
    let opcode = buf.first().copied().unwrap_or_default();
    if opcode != op::CHUNK {
        return Err(corrupt(format!(
            "expected a chunk record, found opcode {opcode:#04x}"
        )));
    }
    let body_len = buf
        .get(1..9)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .unwrap_or_default();
    if body_len != chunk.length - 9 {
        return Err(corrupt(format!(
            "chunk record length {body_len} disagrees with the index ({})",
            chunk.length - 9
        )));
    }
    buf.drain(..9);
    Ok(buf)
}

/// Decodes the body of a chunk record, handing every message and definition to the callbacks.
/// Errors carry `offset`, the chunk record's position in `path`.
pub(crate) fn decode_chunk(
    path: &Path,
    offset: u64,
    expected_uncompressed: Option<u64>,
    body: &[u8],
    mut on_definition: impl FnMut(Definition),
    mut on_message: impl FnMut(DecodedMessage),
) -> Result<()> {
    let mcap_err = |source| BagError::Mcap {
        path: path.to_path_buf(),
        offset,
        source,
    };
    let Record::Chunk { header, data } = mcap::parse_record(op::CHUNK, body).map_err(mcap_err)?
    else {
        return Err(BagError::Corrupt {
            path: path.to_path_buf(),
            offset,
            reason: "record is not a chunk".into(),
        });
    };
    let size = header.uncompressed_size;
    let plausible = match expected_uncompressed {
        Some(expected) => size == expected,
        None if header.compression.is_empty() => size == header.compressed_size,
        None => {
            size <= MAX_UNINDEXED_CHUNK
                && size <= header.compressed_size.saturating_mul(MAX_EXPANSION) + (1 << 20)
        }
    };
    if !plausible {
        return Err(BagError::Corrupt {
            path: path.to_path_buf(),
            offset,
            reason: format!(
                "implausible decompressed chunk size {size} (compressed {} bytes, index says {expected_uncompressed:?})",
                header.compressed_size
            ),
        });
    }
    let corrupt = |reason: String| BagError::Corrupt {
        path: path.to_path_buf(),
        offset,
        reason,
    };
    let plain = decompress(&header, &data).map_err(mcap_err)?;
    if header.uncompressed_crc != 0 && crc32fast::hash(&plain) != header.uncompressed_crc {
        return Err(corrupt("chunk CRC mismatch".into()));
    }
    let mut rest: &[u8] = &plain;
    while !rest.is_empty() {
        let Some((&[opcode], after_op)) = rest.split_first_chunk::<1>() else {
            break;
        };
        let Some((len, after_len)) = after_op.split_first_chunk::<8>() else {
            return Err(corrupt("chunk ends inside a record header".into()));
        };
        let len = usize::try_from(u64::from_le_bytes(*len)).unwrap_or(usize::MAX);
        if len > after_len.len() {
            return Err(corrupt(format!(
                "record of {len} bytes inside the chunk exceeds the chunk"
            )));
        }
        let (record, tail) = after_len.split_at(len);
        rest = tail;
        match mcap::parse_record(opcode, record).map_err(mcap_err)? {
            Record::Message { header, data } => on_message(DecodedMessage {
                channel: header.channel_id,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: data.into_owned(),
            }),
            Record::Schema { header, data } => on_definition(Definition::Schema {
                id: header.id,
                name: header.name,
                encoding: header.encoding,
                data: data.into_owned(),
            }),
            Record::Channel(channel) => on_definition(Definition::Channel(channel)),
            _ => {}
        }
    }
    Ok(())
}

thread_local! {
    /// One zstd decompression context per thread, reused across chunks: creating one costs
    /// more than decoding a small chunk.
    static ZSTD: std::cell::RefCell<Option<zstd::bulk::Decompressor<'static>>> =
        const { std::cell::RefCell::new(None) };
}

/// Decompresses a whole chunk into a buffer of its declared size (already bounded by the
/// caller), so records are only parsed from fully decoded, CRC-checked data.
fn decompress(header: &mcap::records::ChunkHeader, data: &[u8]) -> mcap::McapResult<Vec<u8>> {
    let size = usize::try_from(header.uncompressed_size)
        .map_err(|_| mcap::McapError::ChunkTooLarge(header.uncompressed_size))?;
    match header.compression.as_str() {
        "" => Ok(data.to_vec()),
        "zstd" => {
            let out = ZSTD.with(|cell| -> std::io::Result<Vec<u8>> {
                let mut slot = cell.borrow_mut();
                let decompressor = match slot.as_mut() {
                    Some(d) => d,
                    None => slot.insert(zstd::bulk::Decompressor::new()?),
                };
                decompressor.decompress(data, size)
            })?;
            if out.len() != size {
                return Err(mcap::McapError::DecompressionError(format!(
                    "chunk decompressed to {} bytes, header says {size}",
                    out.len()
                )));
            }
            Ok(out)
        }
        other => Err(mcap::McapError::UnsupportedCompression(other.to_string())),
    }
}
