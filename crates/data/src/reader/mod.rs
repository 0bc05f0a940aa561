//! Validating, streaming readers of episode files and pose-sequence files.
//!
//! On open a reader checks the end magic, footer and summary CRC (so a truncated or damaged
//! file fails before any work), that the file is a poco file of the right kind and version, and
//! that every channel the episodes need is present. It then reads the file once, front to back,
//! checking every chunk CRC before using the chunk and the data CRC at the end, and assembles one
//! episode at a time: memory holds one chunk and one episode. Each episode is checked against its
//! metadata exactly as the writer checks it. The first problem ends the iteration with a
//! [`DataError`] naming the file, the channel, the episode and step.

mod kinds;

use std::marker::PhantomData;
use std::path::Path;

use crate::check::Issue;
use crate::error::{DataError, Location, Result};
use crate::source::{Event, McapSource, SummaryInfo};
use crate::writer::TactileImageEncoding;
use crate::{Episode, PoseSequence};
use crate::{FileKind, topics};
use kinds::{Episodes, Kind, PoseSequences, Slot, parse_part};

/// What the file-level `poco` metadata record says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileInfo {
    /// Episodes or pose sequences.
    pub kind: FileKind,
    /// Format version (this poco reads and writes [`crate::FORMAT_VERSION`]).
    pub format_version: u32,
    /// Version of poco that wrote the file.
    pub poco_version: String,
    /// How tactile images are stored.
    pub tactile_encoding: TactileImageEncoding,
}

/// The episode (or sequence) being assembled.
struct Pending<M> {
    index: usize,
    count: usize,
    meta: M,
    slots: Vec<Slot>,
}

/// The reading machinery shared by both readers.
struct Stream<K: Kind> {
    source: McapSource,
    info: FileInfo,
    first_meta: Option<K::Meta>,
    next_index: usize,
    open: Option<Pending<K::Meta>>,
    finished: bool,
    kind: PhantomData<K>,
}

impl<K: Kind> Stream<K> {
    fn open(path: &Path) -> Result<Self> {
        let mut source = McapSource::open(path)?;
        let info = read_file_info(&mut source, Some(K::KIND))?;
        check_required_channels::<K>(source.path(), source.summary())?;
        Ok(Self {
            source,
            info,
            first_meta: None,
            next_index: 0,
            open: None,
            finished: false,
            kind: PhantomData,
        })
    }

    fn count(&self) -> usize {
        self.source
            .summary()
            .message_counts
            .get(K::BEGIN)
            .copied()
            .unwrap_or(0) as usize
    }

    fn invalid(&self, channel: &str, location: Location, reason: impl Into<String>) -> DataError {
        DataError::Invalid {
            file: self.source.path().to_path_buf(),
            channel: channel.into(),
            location,
            reason: reason.into(),
        }
    }

    fn issue_error(&self, episode: usize, issue: Issue) -> DataError {
        let location = match issue.step {
            Some(step) => Location::Step { episode, step },
            None => Location::Episode(episode),
        };
        self.invalid(issue.channel, location, issue.reason)
    }

    fn here(&self) -> Location {
        match &self.open {
            Some(p) => Location::Episode(p.index),
            None => Location::File,
        }
    }

    fn next_item(&mut self) -> Option<Result<K::Item>> {
        if self.finished {
            return None;
        }
        let result = self.next_inner();
        if !matches!(result, Some(Ok(_))) {
            self.finished = true;
        }
        result
    }

    fn next_inner(&mut self) -> Option<Result<K::Item>> {
        loop {
            match self.source.next_event() {
                None => {
                    let open = self.open.take()?;
                    return Some(Err(DataError::Truncated {
                        file: self.source.path().to_path_buf(),
                        detail: format!(
                            "{} {} has no `{}` message",
                            K::KIND.unit(),
                            open.index,
                            K::END
                        ),
                    }));
                }
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(Event::Metadata(_))) => continue,
                Some(Ok(Event::Message { channel, data })) => {
                    let topic = channel.topic.as_str();
                    let known = topic == K::BEGIN || topic == K::END || K::is_step_topic(topic);
                    if !known {
                        // Channels poco does not know (a user's extra streams) are not its business.
                        continue;
                    }
                    let expected = topics::schema_name(topic).unwrap_or_default();
                    if channel.schema_name != expected
                        || channel.schema_encoding != "jsonschema"
                        || channel.message_encoding != "json"
                    {
                        return Some(Err(self.invalid(
                            topic,
                            self.here(),
                            format!(
                                "schema `{}` ({}), messages `{}`; poco expects schema `{expected}` \
                                 (jsonschema), messages `json`",
                                channel.schema_name,
                                channel.schema_encoding,
                                channel.message_encoding
                            ),
                        )));
                    }
                    let topic = topic.to_string();
                    match self.handle(&topic, &data) {
                        Ok(Some(item)) => return Some(Ok(item)),
                        Ok(None) => {}
                        Err(e) => return Some(Err(e)),
                    }
                }
            }
        }
    }

    fn handle(&mut self, topic: &str, data: &[u8]) -> Result<Option<K::Item>> {
        if topic == K::BEGIN {
            self.begin(data)?;
            return Ok(None);
        }
        if topic == K::END {
            return self.end(data).map(Some);
        }
        let Some(open) = &self.open else {
            return Err(self.invalid(
                topic,
                Location::File,
                format!(
                    "message outside any {} (no `{}` before it)",
                    K::KIND.unit(),
                    K::BEGIN
                ),
            ));
        };
        let e = open.index;
        let parsed = match parse_part(topic, data, self.info.tactile_encoding) {
            Some(p) => p,
            None => return Ok(None),
        };
        let (msg_episode, step, part) =
            parsed.map_err(|reason| self.invalid(topic, Location::Episode(e), reason))?;
        let at = Location::Step { episode: e, step };
        if msg_episode != e {
            return Err(self.invalid(
                topic,
                at,
                format!(
                    "message belongs to {} {msg_episode}, but {} {e} is open",
                    K::KIND.unit(),
                    K::KIND.unit()
                ),
            ));
        }
        if step >= open.count {
            return Err(self.invalid(
                topic,
                at,
                format!(
                    "step index beyond the {} steps the `{}` message declares",
                    open.count,
                    K::BEGIN
                ),
            ));
        }
        if step > open.slots.len() {
            return Err(self.invalid(
                K::PRIMARY,
                Location::Step {
                    episode: e,
                    step: open.slots.len(),
                },
                format!("step has no messages, yet `{topic}` already sends step {step}"),
            ));
        }
        let part = part.map_err(|reason| self.invalid(topic, at, reason))?;
        self.source.position = format!("after channel `{topic}` at {at}");
        let Some(open) = self.open.as_mut() else {
            return Ok(None);
        };
        if step == open.slots.len() {
            open.slots.push(Slot::default());
        }
        let result = open.slots[step].put(part);
        result.map_err(|reason| self.invalid(topic, at, reason))?;
        Ok(None)
    }

    fn begin(&mut self, data: &[u8]) -> Result<()> {
        if let Some(open) = &self.open {
            return Err(self.invalid(
                K::BEGIN,
                Location::Episode(open.index),
                format!(
                    "a new {} begins before this one's `{}` message",
                    K::KIND.unit(),
                    K::END
                ),
            ));
        }
        let here = Location::Episode(self.next_index);
        let begin = K::parse_begin(data).map_err(|r| self.invalid(K::BEGIN, here, r))?;
        if begin.index != self.next_index {
            return Err(self.invalid(
                K::BEGIN,
                here,
                format!(
                    "{} index is {}, expected {} (one is missing or out of order)",
                    K::KIND.unit(),
                    begin.index,
                    self.next_index
                ),
            ));
        }
        if begin.count == 0 {
            return Err(self.invalid(K::BEGIN, here, "declares zero steps"));
        }
        K::check_meta(&begin.meta, self.first_meta.as_ref())
            .map_err(|issue| self.issue_error(begin.index, issue))?;
        if self.first_meta.is_none() {
            for (channel, reason) in K::layout_channels(&begin.meta) {
                if !self.source.summary().has_messages_on(channel) {
                    return Err(DataError::MissingChannel {
                        file: self.source.path().to_path_buf(),
                        channel: channel.into(),
                        reason: reason.into(),
                    });
                }
            }
            self.first_meta = Some(begin.meta.clone());
        }
        self.source.position = format!("after channel `{}` at {here}", K::BEGIN);
        self.open = Some(Pending {
            index: begin.index,
            count: begin.count,
            meta: begin.meta,
            slots: Vec::new(),
        });
        Ok(())
    }

    fn end(&mut self, data: &[u8]) -> Result<K::Item> {
        let Some(open) = self.open.take() else {
            return Err(self.invalid(
                K::END,
                Location::File,
                format!("`{}` without a `{}` before it", K::END, K::BEGIN),
            ));
        };
        let here = Location::Episode(open.index);
        let (index, count) = K::parse_end(data).map_err(|r| self.invalid(K::END, here, r))?;
        if index != open.index || count != open.count {
            return Err(self.invalid(
                K::END,
                here,
                format!(
                    "end marker says {} {index} with {count} steps, the begin marker said {} \
                     with {}",
                    K::KIND.unit(),
                    open.index,
                    open.count
                ),
            ));
        }
        if open.slots.len() < open.count {
            return Err(self.invalid(
                K::PRIMARY,
                Location::Step {
                    episode: open.index,
                    step: open.slots.len(),
                },
                format!(
                    "step has no messages; the {} declares {} steps",
                    K::KIND.unit(),
                    open.count
                ),
            ));
        }
        let item = K::assemble(open.meta, open.slots)
            .map_err(|issue| self.issue_error(open.index, issue))?;
        self.next_index += 1;
        self.source.position = format!("after channel `{}` at {here}", K::END);
        Ok(item)
    }
}

/// Reads the file-level `poco` metadata record, which the writers put before any message.
fn read_file_info(source: &mut McapSource, expected: Option<FileKind>) -> Result<FileInfo> {
    let file = source.path().to_path_buf();
    let wrong = |reason: String| DataError::WrongKind {
        file: file.clone(),
        expected: expected.map(FileKind::unit).unwrap_or("data"),
        reason,
    };
    let metadata = loop {
        match source.next_event() {
            None => {
                return Err(wrong(
                    "it has no `poco` metadata record (not written by poco)".into(),
                ));
            }
            Some(Err(e)) => return Err(e),
            Some(Ok(Event::Metadata(m))) if m.name == crate::FILE_METADATA_NAME => {
                break m.metadata;
            }
            Some(Ok(Event::Metadata(_))) => continue,
            Some(Ok(Event::Message { .. })) => {
                return Err(wrong(
                    "a message comes before any `poco` metadata record (not written by poco)"
                        .into(),
                ));
            }
        }
    };
    let get = |key: &str| metadata.get(key).cloned().unwrap_or_default();
    let format = get("format");
    let kind = FileKind::from_format_name(&format)
        .ok_or_else(|| wrong(format!("unknown poco format `{format}`")))?;
    if expected.is_some_and(|k| k != kind) {
        return Err(wrong(format!(
            "it is a poco {} file (format `{format}`)",
            kind.unit()
        )));
    }
    let version = get("format_version");
    let format_version: u32 = version
        .parse()
        .map_err(|_| wrong(format!("format version `{version}` is not a number")))?;
    if format_version != crate::FORMAT_VERSION {
        return Err(wrong(format!(
            "format version {format_version}; this poco reads version {}",
            crate::FORMAT_VERSION
        )));
    }
    let encoding = get("tactile_image_encoding");
    let tactile_encoding = TactileImageEncoding::from_name(&encoding)
        .ok_or_else(|| wrong(format!("unknown tactile image encoding `{encoding}`")))?;
    Ok(FileInfo {
        kind,
        format_version,
        poco_version: get("poco_version"),
        tactile_encoding,
    })
}

/// The kind of a poco file, from its metadata record (after the checks on open).
pub(crate) fn file_kind(path: &Path) -> Result<FileKind> {
    let mut source = McapSource::open(path)?;
    Ok(read_file_info(&mut source, None)?.kind)
}

fn check_required_channels<K: Kind>(path: &Path, summary: &SummaryInfo) -> Result<()> {
    let episodes = summary.message_counts.get(K::BEGIN).copied().unwrap_or(0);
    let any = K::REQUIRED.iter().any(|t| summary.has_messages_on(t));
    if !any {
        return Ok(());
    }
    for &topic in K::REQUIRED {
        if !summary.has_messages_on(topic) {
            let declared = summary.channels.iter().any(|c| c.topic == topic);
            return Err(DataError::MissingChannel {
                file: path.to_path_buf(),
                channel: topic.into(),
                reason: format!(
                    "every {} needs it and the file holds {episodes} {}s{}",
                    K::KIND.unit(),
                    K::KIND.unit(),
                    if declared {
                        " (the channel is declared but has no messages)"
                    } else {
                        ""
                    }
                ),
            });
        }
    }
    Ok(())
}

/// Reads the episodes of a file one at a time, checking everything (see the module docs).
///
/// ```no_run
/// for episode in poco_data::EpisodeReader::open("data/plug.mcap")? {
///     let episode = episode?;
///     println!("{} seed {}: {} steps", episode.meta.task, episode.meta.seed, episode.step_count());
/// }
/// # Ok::<(), poco_data::DataError>(())
/// ```
pub struct EpisodeReader {
    stream: Stream<Episodes>,
}

impl EpisodeReader {
    /// Opens a file, checking its end, summary, kind, version and channels.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Ok(Self {
            stream: Stream::open(path.as_ref())?,
        })
    }

    /// What the file-level metadata says.
    pub fn info(&self) -> &FileInfo {
        &self.stream.info
    }

    /// Number of episodes, from the file's summary statistics (known before reading them).
    pub fn episode_count(&self) -> usize {
        self.stream.count()
    }

    /// The file.
    pub fn path(&self) -> &Path {
        self.stream.source.path()
    }

    pub(crate) fn summary(&self) -> &SummaryInfo {
        self.stream.source.summary()
    }
}

impl Iterator for EpisodeReader {
    type Item = Result<Episode>;

    /// The next episode, an error (after which the iteration ends), or `None` at the end of a
    /// file whose every check passed.
    fn next(&mut self) -> Option<Result<Episode>> {
        self.stream.next_item()
    }
}

/// Reads the pose sequences of a file one at a time, checking everything.
pub struct PoseSequenceReader {
    stream: Stream<PoseSequences>,
}

impl PoseSequenceReader {
    /// Opens a file, checking its end, summary, kind, version and channels.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Ok(Self {
            stream: Stream::open(path.as_ref())?,
        })
    }

    /// What the file-level metadata says.
    pub fn info(&self) -> &FileInfo {
        &self.stream.info
    }

    /// Number of sequences, from the file's summary statistics.
    pub fn sequence_count(&self) -> usize {
        self.stream.count()
    }

    /// The file.
    pub fn path(&self) -> &Path {
        self.stream.source.path()
    }

    pub(crate) fn summary(&self) -> &SummaryInfo {
        self.stream.source.summary()
    }
}

impl Iterator for PoseSequenceReader {
    type Item = Result<PoseSequence>;

    /// The next sequence, an error (after which the iteration ends), or `None` at the end of a
    /// file whose every check passed.
    fn next(&mut self) -> Option<Result<PoseSequence>> {
        self.stream.next_item()
    }
}
