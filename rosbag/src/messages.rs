//! Iterator over the messages of a bag in log-time order across all its files. Chunks are
//! read lazily, in order of their first log time, and only when they can hold a wanted topic,
//! so reading one topic does not decompress chunks holding only others.

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeSet, BinaryHeap, VecDeque};
use std::fs::File;
use std::sync::Arc;

use crate::chunk::{decode_chunk, read_chunk_record, ChunkRef, DecodedMessage};
use crate::error::{BagError, Result};
use crate::source::{Damage, FileIndex};

/// One message read from a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    /// Topic name.
    pub topic: Arc<str>,
    /// ROS type name of the topic.
    pub ros_type: Arc<str>,
    /// Time the message was recorded, ns since the epoch.
    pub log_time_ns: u64,
    /// Time the message was published, ns since the epoch.
    pub publish_time_ns: u64,
    /// Serialized message (CDR with encapsulation header).
    pub data: Vec<u8>,
}

/// A message waiting in the merge heap, ordered by log time, then file, then position.
struct Queued {
    key: (u64, usize, u64, usize),
    message: RawMessage,
}

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        self.key.cmp(&other.key)
    }
}

struct PendingChunk {
    file: usize,
    chunk: ChunkRef,
}

/// Iterator returned by `BagReader::messages`. Yields `Err` items for damaged chunks or files
/// and keeps going afterwards: truncation/corruption errors of a file come after every message
/// that could be recovered.
pub struct Messages<'a> {
    files: &'a [FileIndex],
    handles: Vec<Option<File>>,
    wanted: Vec<BTreeSet<u16>>,
    pending: Vec<PendingChunk>,
    next_pending: usize,
    heap: BinaryHeap<Reverse<Queued>>,
    deferred: VecDeque<&'a Damage>,
    chunks_decompressed: u64,
}

impl<'a> Messages<'a> {
    /// Plans the read of `topics` (empty: all) over `files`.
    pub(crate) fn new(files: &'a [FileIndex], topics: &[&str]) -> Self {
        let wanted: Vec<BTreeSet<u16>> = files
            .iter()
            .map(|f| {
                f.channels
                    .iter()
                    .filter(|(_, c)| topics.is_empty() || topics.contains(&&*c.topic))
                    .map(|(id, _)| *id)
                    .collect()
            })
            .collect();
        let mut pending = Vec::new();
        let mut heap = BinaryHeap::new();
        for (file_idx, (file, wanted)) in files.iter().zip(&wanted).enumerate() {
            for chunk in &file.chunks {
                let relevant = match &chunk.channels {
                    Some(channels) => !channels.is_disjoint(wanted),
                    None => !wanted.is_empty(),
                };
                if relevant {
                    pending.push(PendingChunk {
                        file: file_idx,
                        chunk: chunk.clone(),
                    });
                }
            }
            for loose in &file.loose {
                if let Some(message) = to_raw(file, wanted, &loose.message) {
                    heap.push(Reverse(Queued {
                        key: (message.log_time_ns, file_idx, loose.offset, 0),
                        message,
                    }));
                }
            }
        }
        pending.sort_by_key(|p| (p.chunk.start, p.file, p.chunk.offset));
        Self {
            files,
            handles: files.iter().map(|_| None).collect(),
            wanted,
            pending,
            next_pending: 0,
            heap,
            deferred: files.iter().flat_map(|f| f.damage.iter()).collect(),
            chunks_decompressed: 0,
        }
    }

    /// Number of chunks this iterator has read and decompressed so far.
    pub fn chunks_decompressed(&self) -> u64 {
        self.chunks_decompressed
    }

    fn load(&mut self, file_idx: usize, chunk: &ChunkRef) -> Result<()> {
        let Some(file) = self.files.get(file_idx) else {
            return Ok(());
        };
        let path = &file.path;
        let handle = match self.handles.get_mut(file_idx) {
            Some(Some(handle)) => handle,
            Some(slot) => slot.insert(File::open(path).map_err(BagError::io(path))?),
            None => return Ok(()),
        };
        let lost = |source: BagError| BagError::DamagedChunk {
            start_ns: chunk.start,
            end_ns: chunk.end,
            source: Box::new(source),
        };
        let body = read_chunk_record(handle, path, chunk).map_err(lost)?;
        self.chunks_decompressed += 1;
        let wanted = self.wanted.get(file_idx);
        let mut decoded = Vec::new();
        decode_chunk(
            path,
            chunk.offset,
            chunk.uncompressed_size,
            &body,
            |_| {},
            |m| decoded.push(m),
        )
        .map_err(lost)?;
        for (pos, m) in decoded.iter().enumerate() {
            if let Some(message) = wanted.and_then(|w| to_raw(file, w, m)) {
                self.heap.push(Reverse(Queued {
                    key: (message.log_time_ns, file_idx, chunk.offset, pos),
                    message,
                }));
            }
        }
        Ok(())
    }
}

fn to_raw(file: &FileIndex, wanted: &BTreeSet<u16>, m: &DecodedMessage) -> Option<RawMessage> {
    if !wanted.contains(&m.channel) {
        return None;
    }
    let channel = file.channels.get(&m.channel)?;
    Some(RawMessage {
        topic: Arc::clone(&channel.topic),
        ros_type: Arc::clone(&channel.ros_type),
        log_time_ns: m.log_time,
        publish_time_ns: m.publish_time,
        data: m.data.clone(),
    })
}

impl Iterator for Messages<'_> {
    type Item = Result<RawMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(next) = self.pending.get(self.next_pending) {
                let due = match self.heap.peek() {
                    None => true,
                    Some(Reverse(top)) => next.chunk.start <= top.key.0,
                };
                if due {
                    let (file, chunk) = (next.file, next.chunk.clone());
                    self.next_pending += 1;
                    if let Err(err) = self.load(file, &chunk) {
                        return Some(Err(err));
                    }
                    continue;
                }
            }
            if let Some(Reverse(top)) = self.heap.pop() {
                return Some(Ok(top.message));
            }
            return self.deferred.pop_front().map(|d| Err(d.to_error()));
        }
    }
}
