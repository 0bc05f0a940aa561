//! The MCAP file being read: checked up front (end magic, footer, summary CRC), then streamed
//! record by record with every CRC checked, holding one chunk in memory at a time.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{ErrorKind, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use mcap::records::{Metadata, Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{DataError, Result};

/// A channel as the file declares it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct ChannelInfo {
    pub topic: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub message_encoding: String,
}

/// What the summary section says, read before any message.
#[derive(Clone, Debug, Default)]
pub(crate) struct SummaryInfo {
    /// Channels in id order.
    pub channels: Vec<ChannelInfo>,
    /// Messages per topic (from the statistics record).
    pub message_counts: BTreeMap<String, u64>,
    /// Number of chunks.
    pub chunk_count: u32,
    /// File size, bytes.
    pub file_size: u64,
}

impl SummaryInfo {
    pub fn has_messages_on(&self, topic: &str) -> bool {
        self.message_counts.get(topic).copied().unwrap_or(0) > 0
    }
}

pub(crate) enum Event {
    Metadata(Metadata),
    Message {
        channel: Rc<ChannelInfo>,
        data: Vec<u8>,
    },
}

pub(crate) struct McapSource {
    path: PathBuf,
    file: File,
    reader: LinearReader,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, Rc<ChannelInfo>>,
    summary: SummaryInfo,
    past_data_end: bool,
    done: bool,
    /// Where the reader had got to, for error messages.
    pub position: String,
}

const MAGIC_LEN: u64 = 8;
/// Footer record: opcode (1) + length (8) + summary_start (8) + summary_offset_start (8) + crc (4).
const FOOTER_LEN: u64 = 29;
/// Cap on any single record or decompressed chunk, unless the file is larger: a damaged length
/// field must not make the reader allocate without bound. The `mcap` crate reserves a chunk's
/// declared uncompressed size before decompressing it, so this is what a file whose chunk
/// header was damaged can make the reader hold at most; 8× the 4 MiB chunks poco's writer
/// makes (`tests/fuzz.rs` checks the reader stays below it).
pub(crate) const MIN_RECORD_LIMIT: u64 = 32 << 20;

fn read_exact_at(file: &mut File, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
    file.seek(SeekFrom::Start(offset))?;
    file.read_exact(buf)
}

impl McapSource {
    pub fn open(path: &Path) -> Result<Self> {
        let io = |action: &'static str| {
            let file = path.to_path_buf();
            move |source| DataError::Io {
                file,
                action,
                source,
            }
        };
        let mut file = File::open(path).map_err(io("open"))?;
        let file_size = file.metadata().map_err(io("stat"))?.len();
        let summary = read_summary(path, &mut file, file_size)?;
        file.seek(SeekFrom::Start(0)).map_err(io("seek in"))?;
        let limit = usize::try_from(file_size.max(MIN_RECORD_LIMIT)).unwrap_or(usize::MAX);
        let options = LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_check_finishes_after_end_magic(true)
            .with_record_length_limit(limit);
        Ok(Self {
            path: path.to_path_buf(),
            file,
            reader: LinearReader::new_with_options(options),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            summary,
            past_data_end: false,
            done: false,
            position: "at the start of the file".into(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn summary(&self) -> &SummaryInfo {
        &self.summary
    }

    fn corrupt(&self, detail: impl Into<String>) -> DataError {
        DataError::Corrupt {
            file: self.path.clone(),
            context: self.position.clone(),
            detail: detail.into(),
        }
    }

    fn mcap_error(&self, e: mcap::McapError) -> DataError {
        // The footer was found on open, so the file is complete: a record that runs past the
        // end has a damaged length field.
        match e {
            mcap::McapError::UnexpectedEof => {
                self.corrupt("a record runs past the end of the file (damaged length field)")
            }
            mcap::McapError::Io(source) if source.kind() == ErrorKind::UnexpectedEof => {
                self.corrupt("a record runs past the end of the file (damaged length field)")
            }
            other => self.corrupt(other.to_string()),
        }
    }

    /// The next metadata record or message; `None` once the end magic has been read and every
    /// CRC has matched.
    pub fn next_event(&mut self) -> Option<Result<Event>> {
        if self.done {
            return None;
        }
        let result = self.next_inner();
        if !matches!(result, Some(Ok(_))) {
            self.done = true;
        }
        result
    }

    fn next_inner(&mut self) -> Option<Result<Event>> {
        loop {
            let Some(event) = self.reader.next_event() else {
                if !self.past_data_end {
                    // A damaged opcode can hide the data-end record, and with it the data CRC.
                    return Some(Err(self.corrupt("the data section has no data-end record")));
                }
                return None;
            };
            let event = match event {
                Ok(event) => event,
                Err(e) => return Some(Err(self.mcap_error(e))),
            };
            let (opcode, data) = match event {
                LinearReadEvent::ReadRequest(n) => {
                    let buf = self.reader.insert(n);
                    let read = loop {
                        match self.file.read(buf) {
                            Ok(k) => break k,
                            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                            Err(source) => {
                                return Some(Err(DataError::Io {
                                    file: self.path.clone(),
                                    action: "read",
                                    source,
                                }));
                            }
                        }
                    };
                    self.reader.notify_read(read);
                    continue;
                }
                LinearReadEvent::Record { opcode, data } => (opcode, data),
            };
            if opcode == op::DATA_END {
                // What follows is the summary: it repeats schemas and channels, and the reader
                // still checks its CRC and the end magic.
                self.past_data_end = true;
                continue;
            }
            if self.past_data_end {
                continue;
            }
            if let Err(detail) = crate::lengths::check_record(opcode, data) {
                return Some(Err(self.corrupt(detail)));
            }
            let record = match mcap::parse_record(opcode, data) {
                Ok(r) => r,
                Err(e) => {
                    let detail = format!("undecodable record (opcode {opcode:#04x}): {e}");
                    return Some(Err(self.corrupt(detail)));
                }
            };
            match record {
                Record::Schema { header, .. } => {
                    let entry = (header.name, header.encoding);
                    if let Some(previous) = self.schemas.get(&header.id)
                        && *previous != entry
                    {
                        let detail =
                            format!("schema id {} is declared twice differently", header.id);
                        return Some(Err(self.corrupt(detail)));
                    }
                    self.schemas.insert(header.id, entry);
                }
                Record::Channel(c) => {
                    let (schema_name, schema_encoding) = if c.schema_id == 0 {
                        (String::new(), String::new())
                    } else if let Some(s) = self.schemas.get(&c.schema_id) {
                        s.clone()
                    } else {
                        let detail = format!(
                            "channel `{}` refers to schema id {} that was never declared",
                            c.topic, c.schema_id
                        );
                        return Some(Err(self.corrupt(detail)));
                    };
                    let info = ChannelInfo {
                        topic: c.topic,
                        schema_name,
                        schema_encoding,
                        message_encoding: c.message_encoding,
                    };
                    if let Some(previous) = self.channels.get(&c.id)
                        && **previous != info
                    {
                        let detail = format!("channel id {} is declared twice differently", c.id);
                        return Some(Err(self.corrupt(detail)));
                    }
                    self.channels.insert(c.id, Rc::new(info));
                }
                Record::Message { header, data } => {
                    let Some(channel) = self.channels.get(&header.channel_id).cloned() else {
                        let detail = format!(
                            "message on channel id {} that was never declared",
                            header.channel_id
                        );
                        return Some(Err(self.corrupt(detail)));
                    };
                    return Some(Ok(Event::Message {
                        channel,
                        data: data.into_owned(),
                    }));
                }
                Record::Metadata(m) => return Some(Ok(Event::Metadata(m))),
                _ => {}
            }
        }
    }
}

/// Reads the footer and the summary section, checking the end magic and the summary CRC.
fn read_summary(path: &Path, file: &mut File, file_size: u64) -> Result<SummaryInfo> {
    let truncated = |detail: String| DataError::Truncated {
        file: path.to_path_buf(),
        detail,
    };
    let corrupt = |context: &str, detail: String| DataError::Corrupt {
        file: path.to_path_buf(),
        context: context.to_string(),
        detail,
    };
    let io = |source| DataError::Io {
        file: path.to_path_buf(),
        action: "read",
        source,
    };
    if file_size < 2 * MAGIC_LEN + FOOTER_LEN {
        return Err(truncated(format!(
            "it has {file_size} bytes, fewer than the {} of an empty MCAP file",
            2 * MAGIC_LEN + FOOTER_LEN
        )));
    }
    let mut magic = [0u8; MAGIC_LEN as usize];
    read_exact_at(file, 0, &mut magic).map_err(io)?;
    if magic != mcap::MAGIC {
        return Err(DataError::WrongKind {
            file: path.to_path_buf(),
            expected: "MCAP",
            reason: "it does not start with the MCAP magic bytes".into(),
        });
    }
    let footer_pos = file_size - MAGIC_LEN - FOOTER_LEN;
    let mut tail = [0u8; (FOOTER_LEN + MAGIC_LEN) as usize];
    read_exact_at(file, footer_pos, &mut tail).map_err(io)?;
    let end_missing = "it does not end with an MCAP footer and end magic (an interrupted write, \
                       an incomplete copy, or a damaged end)";
    if tail[FOOTER_LEN as usize..] != *mcap::MAGIC
        || tail[0] != op::FOOTER
        || tail[1..9] != 20u64.to_le_bytes()
    {
        return Err(truncated(end_missing.into()));
    }
    let u64_at = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&tail[i..i + 8]);
        u64::from_le_bytes(b)
    };
    let summary_start = u64_at(9);
    let summary_crc = u32::from_le_bytes([tail[25], tail[26], tail[27], tail[28]]);
    if summary_start == 0 {
        return Err(DataError::WrongKind {
            file: path.to_path_buf(),
            expected: "poco",
            reason: "it has no summary section (poco's writers always write one)".into(),
        });
    }
    if summary_start < MAGIC_LEN || summary_start > footer_pos {
        return Err(corrupt(
            "footer",
            format!("summary offset {summary_start} lies outside the file"),
        ));
    }
    // The summary CRC covers the summary section and the footer up to the CRC field.
    let covered = footer_pos + 1 + 8 + 16 - summary_start;
    let covered = usize::try_from(covered)
        .map_err(|_| corrupt("footer", "summary section too large".into()))?;
    let mut bytes = vec![0u8; covered];
    read_exact_at(file, summary_start, &mut bytes).map_err(io)?;
    if summary_crc != 0 {
        let computed = crc32fast::hash(&bytes);
        if computed != summary_crc {
            return Err(corrupt(
                "summary section",
                format!("CRC mismatch: stored {summary_crc:08X}, computed {computed:08X}"),
            ));
        }
    }
    let summary_len = (footer_pos - summary_start) as usize;
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    let mut counts_by_id = BTreeMap::new();
    let mut chunk_count = 0;
    // Records one by one (opcode, u64 length, body), each body's declared lengths checked
    // before it is parsed (see `lengths`).
    let mut rest = &bytes[..summary_len];
    while !rest.is_empty() {
        if rest.len() < 9 {
            return Err(corrupt(
                "summary section",
                format!("{} stray bytes after the last record", rest.len()),
            ));
        }
        let opcode = rest[0];
        let mut len = [0u8; 8];
        len.copy_from_slice(&rest[1..9]);
        let len = u64::from_le_bytes(len);
        if len > (rest.len() - 9) as u64 {
            return Err(corrupt(
                "summary section",
                format!(
                    "a record (opcode {opcode:#04x}) declares {len} bytes, but only {} remain",
                    rest.len() - 9
                ),
            ));
        }
        let (data, next) = rest[9..].split_at(len as usize);
        rest = next;
        crate::lengths::check_record(opcode, data).map_err(|d| corrupt("summary section", d))?;
        let record = mcap::parse_record(opcode, data)
            .map_err(|e| corrupt("summary section", e.to_string()))?;
        match record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding) =
                    schemas.get(&c.schema_id).cloned().unwrap_or_default();
                channels.insert(
                    c.id,
                    ChannelInfo {
                        topic: c.topic,
                        schema_name,
                        schema_encoding,
                        message_encoding: c.message_encoding,
                    },
                );
            }
            Record::Statistics(s) => {
                counts_by_id = s.channel_message_counts;
                chunk_count = s.chunk_count;
            }
            _ => {}
        }
    }
    let mut message_counts = BTreeMap::new();
    for (id, count) in counts_by_id {
        if let Some(c) = channels.get(&id) {
            *message_counts.entry(c.topic.clone()).or_insert(0) += count;
        }
    }
    Ok(SummaryInfo {
        channels: channels.into_values().collect(),
        message_counts,
        chunk_count,
        file_size,
    })
}
