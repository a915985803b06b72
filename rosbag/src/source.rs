//! Per-file index of one MCAP storage file: its channels, chunk locations and statistics.
//! Built from the summary section when the file has one, otherwise by a linear scan that
//! recovers every complete record of a file whose writer died (no summary, partial last chunk).

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{op, Record};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};

use crate::chunk::{decode_chunk, ChunkRef, DecodedMessage, Definition};
use crate::error::{BagError, Result};

/// What a channel carries, resolved against its schema.
#[derive(Debug, Clone)]
pub(crate) struct ChannelInfo {
    pub topic: Arc<str>,
    pub ros_type: Arc<str>,
    pub definition: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub qos: String,
    pub type_hash: Option<String>,
}

/// A message stored outside any chunk (unchunked MCAP files), kept in memory.
#[derive(Debug, Clone)]
pub(crate) struct LooseMessage {
    pub offset: u64,
    pub message: DecodedMessage,
}

/// Everything the reader needs to know about one storage file.
#[derive(Debug)]
pub(crate) struct FileIndex {
    pub path: PathBuf,
    pub size: u64,
    pub channels: BTreeMap<u16, ChannelInfo>,
    pub chunks: Vec<ChunkRef>,
    pub loose: Vec<LooseMessage>,
    pub counts: BTreeMap<u16, u64>,
    pub time_range: Option<(u64, u64)>,
    /// Problems found while indexing (corruption, then possibly truncation at the end), in
    /// file order; every intact chunk before, between and after them is still indexed.
    /// Reported by the message iterator after all messages.
    pub damage: Vec<Damage>,
    /// True when the index came from the summary section.
    pub from_summary: bool,
}

/// A damaged spot in a file, kept as plain data so it can be reported more than once.
#[derive(Debug, Clone)]
pub(crate) struct Damage {
    pub path: PathBuf,
    pub offset: u64,
    pub reason: String,
    pub truncated: bool,
}

impl Damage {
    fn truncated(path: &Path, offset: u64, reason: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            offset,
            reason: reason.into(),
            truncated: true,
        }
    }

    /// Records a decoding error of the record at `offset`.
    fn corrupt(path: &Path, offset: u64, err: &BagError) -> Self {
        let reason = match err {
            BagError::Mcap { source, .. } => source.to_string(),
            BagError::Corrupt { reason, .. } => reason.clone(),
            other => other.to_string(),
        };
        Self {
            path: path.to_path_buf(),
            offset,
            reason,
            truncated: false,
        }
    }

    /// The error handed to the caller.
    pub(crate) fn to_error(&self) -> BagError {
        let (path, offset, reason) = (self.path.clone(), self.offset, self.reason.clone());
        if self.truncated {
            BagError::Truncated {
                path,
                offset,
                reason,
            }
        } else {
            BagError::Corrupt {
                path,
                offset,
                reason,
            }
        }
    }
}

/// Indexes `path`. Fails only when the file cannot be opened or does not start like an MCAP
/// file; damage past the magic is recorded in [`FileIndex::damage`].
pub(crate) fn index_file(path: &Path) -> Result<FileIndex> {
    let mut file = File::open(path).map_err(BagError::io(path))?;
    let size = file.metadata().map_err(BagError::io(path))?.len();
    let mut magic = Vec::with_capacity(8);
    (&mut file)
        .take(8)
        .read_to_end(&mut magic)
        .map_err(BagError::io(path))?;
    let mut index = FileIndex {
        path: path.to_path_buf(),
        size,
        channels: BTreeMap::new(),
        chunks: Vec::new(),
        loose: Vec::new(),
        counts: BTreeMap::new(),
        time_range: None,
        damage: Vec::new(),
        from_summary: false,
    };
    if !mcap::MAGIC.starts_with(&magic) {
        return Err(BagError::Corrupt {
            path: path.to_path_buf(),
            offset: 0,
            reason: "not an MCAP file (bad magic)".into(),
        });
    }
    if magic.len() < mcap::MAGIC.len() {
        index.damage.push(Damage::truncated(
            path,
            magic.len() as u64,
            "file ends inside the MCAP magic",
        ));
        return Ok(index);
    }
    // A summary that fails to parse or does not fit the file is ignored: the linear scan
    // finds the same data without trusting it.
    if let Ok(Some(summary)) = read_summary(&mut file, size) {
        if summary_crc_matches(&mut file, size) && from_summary(&mut index, &summary) {
            return Ok(index);
        }
        index = FileIndex {
            channels: BTreeMap::new(),
            chunks: Vec::new(),
            counts: BTreeMap::new(),
            time_range: None,
            ..index
        };
    }
    scan(&mut index, file)?;
    Ok(index)
}

fn read_summary(file: &mut File, size: u64) -> mcap::McapResult<Option<mcap::Summary>> {
    let limit = usize::try_from(size).unwrap_or(usize::MAX);
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(limit),
    );
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(need) => {
                let read = file.read(reader.insert(need))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Checks the footer's summary CRC (the `mcap` summary reader does not), so a corrupted
/// summary is never trusted. A CRC of 0 means the writer did not compute one.
fn summary_crc_matches(file: &mut File, size: u64) -> bool {
    const FOOTER_AND_MAGIC: u64 = 29 + 8;
    let Some(footer_at) = size.checked_sub(FOOTER_AND_MAGIC) else {
        return false;
    };
    let mut tail = [0u8; FOOTER_AND_MAGIC as usize];
    if file.seek(std::io::SeekFrom::Start(footer_at)).is_err()
        || file.read_exact(&mut tail).is_err()
    {
        return false;
    }
    let u64_at = |i: usize| {
        tail.get(i..i + 8)
            .and_then(|b| <[u8; 8]>::try_from(b).ok())
            .map(u64::from_le_bytes)
    };
    let summary_start = u64_at(9).unwrap_or_default();
    let crc = tail
        .get(25..29)
        .and_then(|b| <[u8; 4]>::try_from(b).ok())
        .map(u32::from_le_bytes)
        .unwrap_or_default();
    if crc == 0 {
        return true;
    }
    // The CRC covers the summary section and the footer up to (excluding) the CRC field.
    let crc_end = footer_at + 25;
    if summary_start < 8 || summary_start > crc_end {
        return false;
    }
    let mut hasher = crc32fast::Hasher::new();
    if file.seek(std::io::SeekFrom::Start(summary_start)).is_err() {
        return false;
    }
    let mut region = file.take(crc_end - summary_start);
    let mut buf = [0u8; 1 << 14];
    loop {
        match region.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => hasher.update(buf.get(..n).unwrap_or_default()),
            Err(_) => return false,
        }
    }
    hasher.finalize() == crc
}

/// Fills `index` from a summary; returns false when the summary is not usable for indexed
/// reading (no statistics, unchunked messages, or chunk indexes pointing outside the file).
fn from_summary(index: &mut FileIndex, summary: &mcap::Summary) -> bool {
    let Some(stats) = &summary.stats else {
        return false;
    };
    if stats.message_count > 0 && summary.chunk_indexes.is_empty() {
        return false;
    }
    for chunk in &summary.chunk_indexes {
        let end = chunk.chunk_start_offset.checked_add(chunk.chunk_length);
        if chunk.chunk_start_offset < 8
            || chunk.chunk_length < 9
            || end.is_none_or(|e| e > index.size)
        {
            return false;
        }
        index.chunks.push(ChunkRef {
            offset: chunk.chunk_start_offset,
            length: chunk.chunk_length,
            start: chunk.message_start_time,
            end: chunk.message_end_time,
            channels: (!chunk.message_index_offsets.is_empty())
                .then(|| chunk.message_index_offsets.keys().copied().collect()),
            uncompressed_size: Some(chunk.uncompressed_size),
        });
    }
    for (id, channel) in &summary.channels {
        let schema = channel.schema.as_deref();
        index.channels.insert(
            *id,
            channel_info(
                &channel.topic,
                &channel.message_encoding,
                &channel.metadata,
                schema.map(|s| (s.name.as_str(), s.encoding.as_str(), s.data.as_ref())),
            ),
        );
    }
    index.counts = stats.channel_message_counts.clone();
    index.time_range =
        (stats.message_count > 0).then_some((stats.message_start_time, stats.message_end_time));
    index.from_summary = true;
    true
}

fn channel_info(
    topic: &str,
    message_encoding: &str,
    metadata: &BTreeMap<String, String>,
    schema: Option<(&str, &str, &[u8])>,
) -> ChannelInfo {
    let (ros_type, schema_encoding, definition) = schema.unwrap_or(("", "", &[]));
    ChannelInfo {
        topic: Arc::from(topic),
        ros_type: Arc::from(ros_type),
        definition: String::from_utf8_lossy(definition).into_owned(),
        schema_encoding: schema_encoding.to_string(),
        message_encoding: message_encoding.to_string(),
        qos: metadata
            .get("offered_qos_profiles")
            .cloned()
            .unwrap_or_default(),
        type_hash: metadata.get("topic_type_hash").cloned(),
    }
}

/// Accumulates definitions and statistics during a linear scan.
#[derive(Default)]
struct ScanState {
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
}

impl ScanState {
    fn define(&mut self, index: &mut FileIndex, def: Definition) {
        match def {
            Definition::Schema {
                id,
                name,
                encoding,
                data,
            } => {
                self.schemas.insert(id, (name, encoding, data));
            }
            Definition::Channel(ch) => {
                let schema = self
                    .schemas
                    .get(&ch.schema_id)
                    .map(|(n, e, d)| (n.as_str(), e.as_str(), d.as_slice()));
                let info = channel_info(&ch.topic, &ch.message_encoding, &ch.metadata, schema);
                index.channels.insert(ch.id, info);
            }
        }
    }
}

fn count(index: &mut FileIndex, message: &DecodedMessage) {
    *index.counts.entry(message.channel).or_default() += 1;
    let t = message.log_time;
    index.time_range = Some(match index.time_range {
        None => (t, t),
        Some((a, b)) => (a.min(t), b.max(t)),
    });
}

/// Walks the records after the magic until the data section ends, indexing every complete
/// record. At a damaged record it records the damage in `index.damage` and goes on from the
/// next intact chunk ([`next_intact_chunk`]), if there is one.
fn scan(index: &mut FileIndex, file: File) -> Result<()> {
    let path = index.path.clone();
    let size = index.size;
    let mut reader = BufReader::with_capacity(1 << 16, file);
    let mut state = ScanState::default();
    let mut offset = 8u64;
    let truncated = |offset: u64, reason: String| Damage::truncated(&path, offset, reason);
    'scan: loop {
        reader
            .seek(std::io::SeekFrom::Start(offset))
            .map_err(BagError::io(&path))?;
        let damage = scan_from(index, &mut reader, &mut state, offset, &truncated)?;
        let Some(mut damage) = damage else {
            return Ok(());
        };
        // Damage at the very end (nothing after it) is what a killed writer leaves.
        if damage.truncated && damage.offset + 9 > size {
            index.damage.push(damage);
            return Ok(());
        }
        match next_intact_chunk(&path, reader.get_mut(), size, damage.offset + 1)? {
            Some(next) => {
                damage.reason = format!(
                    "{}; {} bytes skipped to the next intact chunk at byte {next}",
                    damage.reason,
                    next - damage.offset
                );
                damage.truncated = false;
                index.damage.push(damage);
                offset = next;
                continue 'scan;
            }
            None => {
                index.damage.push(damage);
                return Ok(());
            }
        }
    }
}

/// Scans records from `offset` until the data section ends (`None`) or a damaged record
/// (returned).
fn scan_from(
    index: &mut FileIndex,
    reader: &mut BufReader<File>,
    state: &mut ScanState,
    mut offset: u64,
    truncated: &dyn Fn(u64, String) -> Damage,
) -> Result<Option<Damage>> {
    let path = index.path.clone();
    let size = index.size;
    loop {
        let remaining = size - offset;
        if remaining == 0 {
            return Ok(Some(truncated(
                offset,
                "file ends without a DataEnd record (writer did not finish)".into(),
            )));
        }
        if remaining < 9 {
            return Ok(Some(truncated(offset, "incomplete record header".into())));
        }
        let mut head = [0u8; 9];
        reader.read_exact(&mut head).map_err(BagError::io(&path))?;
        let [opcode, len @ ..] = head;
        let len = u64::from_le_bytes(len);
        if len > remaining - 9 {
            return Ok(Some(truncated(
                offset,
                format!(
                    "record (opcode {opcode:#04x}) of {len} bytes extends past the end of the file ({size} bytes)"
                ),
            )));
        }
        // `len` fits in the file, so this allocation is bounded by the file size.
        let mut body = vec![0u8; len as usize];
        reader.read_exact(&mut body).map_err(BagError::io(&path))?;
        let record_len = 9 + len;
        if opcode == op::CHUNK {
            let mut channels = BTreeSet::new();
            let mut start = u64::MAX;
            let mut messages = Vec::new();
            let decoded = decode_chunk(
                &path,
                offset,
                None,
                &body,
                |def| state.define(index, def),
                |m| messages.push(m),
            );
            if let Err(err) = decoded {
                return Ok(Some(Damage::corrupt(&path, offset, &err)));
            }
            let mut end = 0;
            for m in &messages {
                channels.insert(m.channel);
                start = start.min(m.log_time);
                end = end.max(m.log_time);
                count(index, m);
            }
            if !messages.is_empty() {
                index.chunks.push(ChunkRef {
                    offset,
                    length: record_len,
                    start,
                    end,
                    channels: Some(channels),
                    uncompressed_size: None,
                });
            }
        } else {
            let record = match mcap::parse_record(opcode, &body) {
                Ok(record) => record,
                Err(source) => {
                    let err = BagError::Mcap {
                        path: path.clone(),
                        offset,
                        source,
                    };
                    return Ok(Some(Damage::corrupt(&path, offset, &err)));
                }
            };
            match record {
                Record::Schema { header, data } => state.define(
                    index,
                    Definition::Schema {
                        id: header.id,
                        name: header.name,
                        encoding: header.encoding,
                        data: data.into_owned(),
                    },
                ),
                Record::Channel(ch) => state.define(index, Definition::Channel(ch)),
                Record::Message { header, data } => {
                    let message = DecodedMessage {
                        channel: header.channel_id,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: data.into_owned(),
                    };
                    count(index, &message);
                    index.loose.push(LooseMessage { offset, message });
                }
                Record::DataEnd(_) | Record::Footer(_) => return Ok(None),
                _ => {}
            }
        }
        offset += record_len;
    }
}

/// The offset of the first chunk record at or after `from` that decodes whole (its records
/// parse, its CRC matches where the writer stored one), searching the file byte by byte; `None`
/// when no intact chunk follows. A random byte run passes for a chunk header only if it also
/// has a length that fits the file and a body that decompresses to valid records.
fn next_intact_chunk(path: &Path, file: &mut File, size: u64, from: u64) -> Result<Option<u64>> {
    const BLOCK: usize = 1 << 20;
    /// Smallest chunk body: three u64 times/sizes, the CRC, an empty compression string and
    /// the records length.
    const MIN_CHUNK_BODY: u64 = 8 + 8 + 8 + 4 + 4 + 8;
    let mut block = vec![0u8; BLOCK];
    let mut at = from;
    while at + 9 <= size {
        file.seek(std::io::SeekFrom::Start(at))
            .map_err(BagError::io(path))?;
        let want = usize::try_from((size - at).min(BLOCK as u64)).unwrap_or(BLOCK);
        let got = &mut block[..want];
        file.read_exact(got).map_err(BagError::io(path))?;
        // Candidates whose 9-byte header lies inside this block; the next block starts at the
        // first position not examined here.
        let last = want.saturating_sub(9);
        for i in 0..=last {
            if got[i] != op::CHUNK {
                continue;
            }
            let mut len = [0u8; 8];
            len.copy_from_slice(&got[i + 1..i + 9]);
            let len = u64::from_le_bytes(len);
            let start = at + i as u64;
            if len < MIN_CHUNK_BODY || len > size - start - 9 {
                continue;
            }
            let mut body = vec![0u8; len as usize];
            file.seek(std::io::SeekFrom::Start(start + 9))
                .map_err(BagError::io(path))?;
            file.read_exact(&mut body).map_err(BagError::io(path))?;
            if decode_chunk(path, start, None, &body, |_| {}, |_| {}).is_ok() {
                return Ok(Some(start));
            }
        }
        at += (last + 1) as u64;
    }
    Ok(None)
}
