//! Checkpoints: named tensors in safetensors files, written atomically, read with every
//! name, dtype and shape checked.
//!
//! Values are stored little-endian `F32`; integer counters (BatchNorm's
//! `num_batches_tracked`) as `I64`, as PyTorch does, so files load in
//! `safetensors.torch.load_file` and map onto `state_dict()`s. Reading decodes bytes with
//! `chunks_exact` (the format does not align tensor data), accepting `F32`, `F64`, `I64`
//! and `I32`.

use crate::error::{Result, TensorError};
use crate::param::{ParamStore, under_prefix};
use crate::tensor::Tensor;
use safetensors::tensor::{Dtype, TensorView};
use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A named tensor with its on-disk element type.
struct Entry {
    name: String,
    shape: Vec<usize>,
    dtype: Dtype,
    bytes: Vec<u8>,
}

fn ck(path: &Path, msg: impl Into<String>) -> TensorError {
    TensorError::Checkpoint {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

fn encode(name: &str, t: &Tensor, as_i64: bool) -> Entry {
    let bytes = if as_i64 {
        t.data()
            .iter()
            .flat_map(|&v| (v.round() as i64).to_le_bytes())
            .collect()
    } else {
        t.data().iter().flat_map(|v| v.to_le_bytes()).collect()
    };
    Entry {
        name: name.to_string(),
        shape: t.dims().to_vec(),
        dtype: if as_i64 { Dtype::I64 } else { Dtype::F32 },
        bytes,
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, fsync,
/// rename over the target, fsync of the directory. An interrupted write leaves the old file.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |source: std::io::Error, p: &Path| TensorError::Io {
        path: p.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let file_name = path
        .file_name()
        .ok_or_else(|| ck(path, "the path has no file name"))?
        .to_string_lossy()
        .to_string();
    let tmp = dir.join(format!(".{file_name}.tmp{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| io(e, &tmp))?;
        f.write_all(bytes).map_err(|e| io(e, &tmp))?;
        f.sync_all().map_err(|e| io(e, &tmp))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| io(e, path))?;
        // Persist the rename itself (best effort: not every platform can open a directory).
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn serialize(
    path: &Path,
    entries: &[Entry],
    metadata: Option<HashMap<String, String>>,
) -> Result<Vec<u8>> {
    let mut seen = HashSet::new();
    let mut views = Vec::with_capacity(entries.len());
    for e in entries {
        if !seen.insert(e.name.as_str()) {
            return Err(ck(path, format!("tensor `{}` appears twice", e.name)));
        }
        let v = TensorView::new(e.dtype, e.shape.clone(), &e.bytes)
            .map_err(|err| ck(path, format!("tensor `{}`: {err}", e.name)))?;
        views.push((e.name.clone(), v));
    }
    safetensors::tensor::serialize(views, metadata).map_err(|err| ck(path, err.to_string()))
}

/// Saves named tensors (all as `F32`) to a safetensors file, atomically.
pub fn save_tensors(path: impl AsRef<Path>, tensors: &[(String, Tensor)]) -> Result<()> {
    let path = path.as_ref();
    let entries: Vec<Entry> = tensors.iter().map(|(n, t)| encode(n, t, false)).collect();
    let bytes = serialize(path, &entries, None)?;
    write_atomic(path, &bytes)
}

/// Largest header poco reads (the safetensors format's own bound).
const MAX_HEADER_BYTES: u64 = 100_000_000;

/// A tensor as a safetensors header declares it, before any of its data is read.
#[derive(Clone, Debug, PartialEq)]
pub struct DeclaredTensor {
    /// Its name.
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Element type as the format names it (`F32`, `I64`, …).
    pub dtype: String,
}

/// One tensor of the header with its place in the data section.
struct Slot {
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    start: u64,
    end: u64,
}

/// Reads every tensor of a safetensors file, in name order, converting `F64`/`I64`/`I32` to
/// `f32`. Truncated or corrupt files give an error naming the file (and the tensor, where
/// one is at fault).
///
/// The header is read and checked first: every declared size must agree with its shape and
/// the data offsets must tile the rest of the file exactly, so no allocation exceeds what the
/// file holds; the data is then streamed tensor by tensor (no copy of the whole file).
pub fn load_tensors(path: impl AsRef<Path>) -> Result<Vec<(String, Tensor)>> {
    load_tensors_checked(path, |_| Ok::<(), TensorError>(()))
}

/// [`load_tensors`], with `check` called on every declared tensor (name order) after the
/// header is read and before any tensor data is: a caller that knows which names and shapes
/// it expects refuses a file that claims others without allocating for them.
pub fn load_tensors_checked<E: From<TensorError>>(
    path: impl AsRef<Path>,
    check: impl FnOnce(&[DeclaredTensor]) -> std::result::Result<(), E>,
) -> std::result::Result<Vec<(String, Tensor)>, E> {
    let path = path.as_ref();
    let (mut reader, slots) = open_header(path)?;
    check(&declared(&slots))?;
    Ok(read_data(path, &mut reader, slots)?)
}

/// Opens `path` and reads its header; the reader is left at the start of the data.
fn open_header(path: &Path) -> Result<(std::io::BufReader<std::fs::File>, Vec<Slot>)> {
    let io = |source| TensorError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let mut reader = std::io::BufReader::new(file);
    let slots = read_header(path, &mut reader, len)?;
    Ok((reader, slots))
}

/// The tensors a safetensors file declares (name order), from its header alone.
pub fn declared_tensors(path: impl AsRef<Path>) -> Result<Vec<DeclaredTensor>> {
    let (_, slots) = open_header(path.as_ref())?;
    Ok(declared(&slots))
}

fn declared(slots: &[Slot]) -> Vec<DeclaredTensor> {
    let mut out: Vec<DeclaredTensor> = slots
        .iter()
        .map(|s| DeclaredTensor {
            name: s.name.clone(),
            shape: s.shape.clone(),
            dtype: format!("{:?}", s.dtype),
        })
        .collect();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

fn corrupt(path: &Path, msg: impl std::fmt::Display) -> TensorError {
    ck(
        path,
        format!("not a valid safetensors file (truncated or corrupt?): {msg}"),
    )
}

/// Bytes per element of the element types poco reads.
fn element_bytes(dtype: Dtype) -> usize {
    match dtype {
        Dtype::F64 | Dtype::I64 => 8,
        _ => 4,
    }
}

/// Reads and checks the header of a file of `len` bytes: slots in data order, tiling the data
/// section exactly.
fn read_header(path: &Path, reader: &mut impl std::io::Read, len: u64) -> Result<Vec<Slot>> {
    let mut n_bytes = [0u8; 8];
    if len < 8 {
        return Err(corrupt(
            path,
            format!("{len} bytes, shorter than the 8-byte header length"),
        ));
    }
    reader
        .read_exact(&mut n_bytes)
        .map_err(|e| corrupt(path, e))?;
    let n = u64::from_le_bytes(n_bytes);
    if n > MAX_HEADER_BYTES || n > len - 8 {
        return Err(corrupt(
            path,
            format!("a header of {n} bytes in a file of {len} bytes"),
        ));
    }
    let mut header = vec![0u8; n as usize];
    reader
        .read_exact(&mut header)
        .map_err(|e| corrupt(path, e))?;
    let text = std::str::from_utf8(&header).map_err(|e| corrupt(path, e))?;
    let entries: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(text).map_err(|e| corrupt(path, e))?;
    let mut slots = Vec::new();
    for (name, entry) in entries {
        if name == "__metadata__" {
            continue;
        }
        let bad = |what: &str| corrupt(path, format!("tensor `{name}`: {what}"));
        let dtype = entry
            .get("dtype")
            .and_then(|d| d.as_str())
            .ok_or_else(|| bad("no dtype"))?;
        let (dtype, size) = match dtype {
            "F32" => (Dtype::F32, 4u64),
            "I32" => (Dtype::I32, 4),
            "F64" => (Dtype::F64, 8),
            "I64" => (Dtype::I64, 8),
            other => {
                return Err(ck(
                    path,
                    format!("tensor `{name}` has dtype {other}; poco reads F32, F64, I64, I32"),
                ));
            }
        };
        let numbers = |key: &str| -> Option<Vec<u64>> {
            entry
                .get(key)?
                .as_array()?
                .iter()
                .map(|v| v.as_u64())
                .collect()
        };
        let shape = numbers("shape").ok_or_else(|| bad("no shape of non-negative integers"))?;
        let offsets = numbers("data_offsets")
            .filter(|o| o.len() == 2)
            .ok_or_else(|| bad("no data_offsets [start, end]"))?;
        let (start, end) = (offsets[0], offsets[1]);
        let bytes = shape.iter().try_fold(size, |acc, &d| acc.checked_mul(d));
        if end < start || bytes != Some(end - start) {
            return Err(corrupt(
                path,
                format!(
                    "tensor `{name}` of shape {shape:?} ({dtype:?}) spans bytes {start}..{end}"
                ),
            ));
        }
        let shape = shape
            .iter()
            .map(|&d| usize::try_from(d).map_err(|_| bad("a dimension beyond usize")))
            .collect::<Result<Vec<usize>>>()?;
        slots.push(Slot {
            name,
            dtype,
            shape,
            start,
            end,
        });
    }
    slots.sort_by_key(|s| (s.start, s.end));
    let data = len - 8 - n;
    let mut at = 0u64;
    for s in &slots {
        if s.start != at {
            return Err(corrupt(
                path,
                format!(
                    "tensor `{}` starts at byte {} of the data, not {at}",
                    s.name, s.start
                ),
            ));
        }
        at = s.end;
    }
    if at != data {
        return Err(corrupt(
            path,
            format!("the header declares {at} data bytes, the file holds {data}"),
        ));
    }
    Ok(slots)
}

/// Streams the tensors of `slots` (in data order) from `reader`; returns them in name order.
fn read_data(
    path: &Path,
    reader: &mut impl std::io::Read,
    slots: Vec<Slot>,
) -> Result<Vec<(String, Tensor)>> {
    const CHUNK: usize = 1 << 16;
    let mut buf = vec![0u8; CHUNK];
    let mut out = Vec::with_capacity(slots.len());
    for slot in slots {
        let size = element_bytes(slot.dtype);
        let total = (slot.end - slot.start) as usize;
        let mut vals: Vec<f32> = Vec::with_capacity(total / size);
        let mut left = total;
        while left > 0 {
            let take = left.min(CHUNK - CHUNK % size);
            reader
                .read_exact(&mut buf[..take])
                .map_err(|e| corrupt(path, format!("tensor `{}`: {e}", slot.name)))?;
            let raw = &buf[..take];
            match slot.dtype {
                Dtype::F32 => vals.extend(
                    raw.chunks_exact(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
                ),
                Dtype::F64 => vals.extend(raw.chunks_exact(8).map(|c| {
                    f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })),
                Dtype::I64 => vals.extend(raw.chunks_exact(8).map(|c| {
                    i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })),
                _ => vals.extend(
                    raw.chunks_exact(4)
                        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32),
                ),
            }
            left -= take;
        }
        let t = Tensor::from_vec(vals, &slot.shape)
            .map_err(|e| ck(path, format!("tensor `{}`: {e}", slot.name)))?;
        out.push((slot.name, t));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

#[cfg(test)]
fn decode(path: &Path, bytes: &[u8]) -> Result<Vec<(String, Tensor)>> {
    let mut reader = std::io::Cursor::new(bytes);
    let slots = read_header(path, &mut reader, bytes.len() as u64)?;
    read_data(path, &mut reader, slots)
}

impl ParamStore {
    /// Saves every parameter and buffer (names as in the store) to `path`, atomically.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.save_under(path, "")
    }

    /// Saves the tensors under `prefix` with the prefix stripped (`pose.conv1.weight` →
    /// `conv1.weight`), e.g. to ship one sub-model on its own.
    pub fn save_under(&self, path: impl AsRef<Path>, prefix: &str) -> Result<()> {
        let path = path.as_ref();
        let strip = |n: &str| -> String {
            if prefix.is_empty() {
                n.to_string()
            } else {
                n[prefix.len()..].trim_start_matches('.').to_string()
            }
        };
        let entries: Vec<Entry> = self
            .under(prefix)
            .iter()
            .map(|p| encode(&strip(p.name()), &p.detached(), p.is_integer()))
            .collect();
        if entries.is_empty() {
            return Err(ck(path, format!("no tensor lies under prefix `{prefix}`")));
        }
        let bytes = serialize(path, &entries, None)?;
        write_atomic(path, &bytes)
    }

    /// Loads every parameter and buffer from `path`. Strict: the file must hold exactly the
    /// store's names with the same shapes; nothing is changed unless everything matches.
    pub fn load(&self, path: impl AsRef<Path>) -> Result<()> {
        self.load_under(path, "")
    }

    /// Loads a file saved by [`ParamStore::save_under`] into the tensors under `prefix`
    /// (strict on that sub-tree).
    pub fn load_under(&self, path: impl AsRef<Path>, prefix: &str) -> Result<()> {
        let path = path.as_ref();
        let targets = self.under(prefix);
        let full = |n: &str| {
            if prefix.is_empty() {
                n.to_string()
            } else {
                format!("{prefix}.{n}")
            }
        };
        // Names and shapes are checked on the header, before any tensor data is read.
        let tensors = load_tensors_checked(path, |declared| {
            let file: HashMap<String, &DeclaredTensor> =
                declared.iter().map(|d| (full(&d.name), d)).collect();
            for p in &targets {
                match file.get(p.name()) {
                    None => return Err(ck(path, format!("tensor `{}` is missing", p.name()))),
                    Some(d) if d.shape.as_slice() != p.shape().dims() => {
                        return Err(ck(
                            path,
                            format!(
                                "tensor `{}` has shape {:?} in the file but {} in the model",
                                p.name(),
                                d.shape,
                                p.shape()
                            ),
                        ));
                    }
                    _ => {}
                }
            }
            let wanted: HashSet<&str> = targets.iter().map(|p| p.name()).collect();
            if let Some(extra) = file
                .keys()
                .find(|n| !wanted.contains(n.as_str()) || !under_prefix(n, prefix))
            {
                return Err(ck(path, format!("tensor `{extra}` is not in the model")));
            }
            Ok(())
        })?;
        let file: HashMap<String, &Tensor> = tensors.iter().map(|(n, t)| (full(n), t)).collect();
        for p in &targets {
            if let Some(t) = file.get(p.name())
                && !t.all_finite()
            {
                return Err(ck(
                    path,
                    format!("tensor `{}` holds NaN or infinite values", p.name()),
                ));
            }
        }
        for p in &targets {
            if let Some(t) = file.get(p.name()) {
                p.set(t)?;
            }
        }
        Ok(())
    }
}

/// Saves an optimiser's or EMA's state tensors (see [`AdamW::state_tensors`](crate::optim::AdamW::state_tensors)).
pub fn save_state(path: impl AsRef<Path>, tensors: &[(String, Tensor)]) -> Result<()> {
    save_tensors(path, tensors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_rejects_garbage_with_file_name() {
        let e = decode(Path::new("x.safetensors"), b"not a file")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("checkpoint x.safetensors:"), "{e}");
    }
}
