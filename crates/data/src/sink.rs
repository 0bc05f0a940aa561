//! The MCAP file under construction: a temporary file beside the final one, renamed into place
//! only when the writer finishes, so an interrupted run never leaves a half file under the final
//! name.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::error::{DataError, Location, Result};
use crate::schemas::schema_text;
use crate::topics;

/// Tuning of the MCAP container shared by poco's writers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ContainerOptions {
    pub chunk_size_bytes: u64,
    pub compress: bool,
}

pub(crate) struct McapSink {
    final_path: PathBuf,
    temp_path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: BTreeMap<&'static str, u16>,
    sequences: BTreeMap<u16, u32>,
    failure: Option<String>,
}

/// `dir/name.mcap` → `dir/name.mcap.<pid>-<n>.partial`.
fn temp_path_for(path: &Path) -> Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| DataError::Io {
        file: path.to_path_buf(),
        action: "create (the path names no file)",
        source: std::io::Error::from(std::io::ErrorKind::InvalidInput),
    })?;
    // Process id and a per-process counter: two writers never share a temporary file.
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let mut temp = name.to_os_string();
    temp.push(format!(".{}-{n}.partial", std::process::id()));
    Ok(path.with_file_name(temp))
}

impl McapSink {
    /// Opens the temporary file and writes the MCAP header and the file-level `poco` metadata
    /// record.
    pub fn create(
        path: &Path,
        options: ContainerOptions,
        file_metadata: BTreeMap<String, String>,
    ) -> Result<Self> {
        let temp_path = temp_path_for(path)?;
        // Temporaries of writers that died before finishing (kill -9) are removed.
        if let Some(name) = path.file_name().map(|n| n.to_string_lossy().to_string()) {
            let dir = match path.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                _ => PathBuf::from("."),
            };
            crate::stale::sweep_abandoned(&dir, |n| crate::stale::partial_writer(&name, n));
        }
        let file = File::create(&temp_path).map_err(|source| DataError::Io {
            file: path.to_path_buf(),
            action: "create the temporary file for",
            source,
        })?;
        let compression = options.compress.then_some(mcap::Compression::Zstd);
        let mcap_options = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(options.chunk_size_bytes.max(1)))
            // One compression thread: the bytes must not depend on the machine's core count.
            .compression_threads(0)
            .library(format!(
                "poco-data/{} ({})",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ));
        let mut sink = Self {
            final_path: path.to_path_buf(),
            temp_path,
            writer: None,
            channels: BTreeMap::new(),
            sequences: BTreeMap::new(),
            failure: None,
        };
        let writer = mcap_options
            .create(BufWriter::new(file))
            .map_err(|e| sink.mcap_error("start the MCAP file", e))?;
        sink.writer = Some(writer);
        let metadata = mcap::records::Metadata {
            name: crate::FILE_METADATA_NAME.into(),
            metadata: file_metadata,
        };
        sink.with_writer("write the file metadata", |w| w.write_metadata(&metadata))?;
        Ok(sink)
    }

    pub fn path(&self) -> &Path {
        &self.final_path
    }

    fn mcap_error(&mut self, what: &str, e: mcap::McapError) -> DataError {
        let reason = format!("cannot {what}: {e}");
        self.failure = Some(reason.clone());
        match e {
            mcap::McapError::Io(source) => DataError::Io {
                file: self.final_path.clone(),
                action: "write",
                source,
            },
            other => DataError::Corrupt {
                file: self.final_path.clone(),
                context: format!("while writing: {what}"),
                detail: other.to_string(),
            },
        }
    }

    fn with_writer<T>(
        &mut self,
        what: &str,
        f: impl FnOnce(&mut mcap::Writer<BufWriter<File>>) -> mcap::McapResult<T>,
    ) -> Result<T> {
        if let Some(reason) = &self.failure {
            return Err(DataError::WriterPoisoned {
                file: self.final_path.clone(),
                reason: reason.clone(),
            });
        }
        let Some(writer) = self.writer.as_mut() else {
            return Err(DataError::WriterPoisoned {
                file: self.final_path.clone(),
                reason: "the file was already finished".into(),
            });
        };
        match f(writer) {
            Ok(v) => Ok(v),
            Err(e) => Err(self.mcap_error(what, e)),
        }
    }

    /// Marks the file as unusable: later writes fail with [`DataError::WriterPoisoned`].
    pub fn poison(&mut self, reason: &str) {
        if self.failure.is_none() {
            self.failure = Some(reason.to_string());
        }
    }

    /// Declares a channel (and its schema) once; later calls for the same topic do nothing.
    pub fn add_channel(&mut self, topic: &'static str) -> Result<()> {
        if self.channels.contains_key(topic) {
            return Ok(());
        }
        let (name, text) = match topics::schema_name(topic).and_then(|n| Some((n, schema_text(n)?)))
        {
            Some(pair) => pair,
            None => {
                return Err(DataError::Invalid {
                    file: self.final_path.clone(),
                    channel: topic.into(),
                    location: Location::File,
                    reason: "poco defines no schema for this topic".into(),
                });
            }
        };
        let id = self.with_writer("add a channel", |w| {
            let schema = w.add_schema(name, "jsonschema", &text)?;
            w.add_channel(schema, topic, "json", &BTreeMap::new())
        })?;
        self.channels.insert(topic, id);
        Ok(())
    }

    /// Writes one message at `log_time_ns` on a declared channel.
    pub fn write(&mut self, topic: &'static str, log_time_ns: u64, data: &[u8]) -> Result<()> {
        let Some(&channel_id) = self.channels.get(topic) else {
            return Err(DataError::Invalid {
                file: self.final_path.clone(),
                channel: topic.into(),
                location: Location::File,
                reason: "message for a channel that was never declared".into(),
            });
        };
        let sequence = self.sequences.entry(channel_id).or_insert(0);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        *sequence = sequence.wrapping_add(1);
        self.with_writer("write a message", |w| {
            w.write_to_known_channel(&header, data)
        })
    }

    /// Writes the summary and footer, flushes and syncs the temporary file and renames it to
    /// the final name. Returns the file size in bytes.
    pub fn finish(mut self) -> Result<u64> {
        self.with_writer("finish the MCAP file", |w| w.finish().map(|_| ()))?;
        let Some(writer) = self.writer.take() else {
            return Err(DataError::WriterPoisoned {
                file: self.final_path.clone(),
                reason: "the file was already finished".into(),
            });
        };
        let result = Self::close_and_rename(writer, &self.temp_path, &self.final_path);
        if result.is_err() {
            let _ = std::fs::remove_file(&self.temp_path);
        }
        result
    }

    fn close_and_rename(
        writer: mcap::Writer<BufWriter<File>>,
        temp_path: &Path,
        final_path: &Path,
    ) -> Result<u64> {
        let io = |action: &'static str| {
            let file = final_path.to_path_buf();
            move |source| DataError::Io {
                file,
                action,
                source,
            }
        };
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| io("flush")(e.into_error()))?;
        file.sync_all().map_err(io("sync the temporary file of"))?;
        let size = file
            .metadata()
            .map_err(io("stat the temporary file of"))?
            .len();
        drop(file);
        std::fs::rename(temp_path, final_path)
            .map_err(io("rename the finished temporary file to"))?;
        // Best effort: make the rename itself durable (not every platform can sync a directory).
        if let Some(dir) = final_path.parent().filter(|d| !d.as_os_str().is_empty())
            && let Ok(dir) = File::open(dir)
        {
            let _ = dir.sync_all();
        }
        Ok(size)
    }
}

impl Drop for McapSink {
    /// An unfinished file is abandoned: its temporary file is removed, the final name untouched.
    fn drop(&mut self) {
        if let Some(writer) = self.writer.take() {
            drop(writer.into_inner());
            let _ = std::fs::remove_file(&self.temp_path);
        }
    }
}
