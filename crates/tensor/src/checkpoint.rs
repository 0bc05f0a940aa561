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
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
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

/// Reads every tensor of a safetensors file, in name order, converting `F64`/`I64`/`I32` to
/// `f32`. Truncated or corrupt files give an error naming the file (and the tensor, where
/// one is at fault).
pub fn load_tensors(path: impl AsRef<Path>) -> Result<Vec<(String, Tensor)>> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| TensorError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode(path, &bytes)
}

fn decode(path: &Path, bytes: &[u8]) -> Result<Vec<(String, Tensor)>> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| {
        ck(
            path,
            format!("not a valid safetensors file (truncated or corrupt?): {e}"),
        )
    })?;
    let mut names: Vec<String> = st.names().into_iter().map(|s| s.to_string()).collect();
    names.sort();
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let view = st
            .tensor(&name)
            .map_err(|e| ck(path, format!("tensor `{name}`: {e}")))?;
        let raw = view.data();
        let vals: Vec<f32> = match view.dtype() {
            Dtype::F32 => raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F64 => raw
                .chunks_exact(8)
                .map(|c| {
                    f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })
                .collect(),
            Dtype::I64 => raw
                .chunks_exact(8)
                .map(|c| {
                    i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })
                .collect(),
            Dtype::I32 => raw
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32)
                .collect(),
            other => {
                return Err(ck(
                    path,
                    format!("tensor `{name}` has dtype {other:?}; poco reads F32, F64, I64, I32"),
                ));
            }
        };
        let t = Tensor::from_vec(vals, view.shape())
            .map_err(|e| ck(path, format!("tensor `{name}`: {e}")))?;
        out.push((name, t));
    }
    Ok(out)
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
        let tensors = load_tensors(path)?;
        let targets = self.under(prefix);
        let full = |n: &str| {
            if prefix.is_empty() {
                n.to_string()
            } else {
                format!("{prefix}.{n}")
            }
        };
        let file: HashMap<String, &Tensor> = tensors.iter().map(|(n, t)| (full(n), t)).collect();
        for p in &targets {
            match file.get(p.name()) {
                None => return Err(ck(path, format!("tensor `{}` is missing", p.name()))),
                Some(t) if t.shape() != p.shape() => {
                    return Err(ck(
                        path,
                        format!(
                            "tensor `{}` has shape {} in the file but {} in the model",
                            p.name(),
                            t.shape(),
                            p.shape()
                        ),
                    ));
                }
                Some(t) if !t.all_finite() => {
                    return Err(ck(
                        path,
                        format!("tensor `{}` holds NaN or infinite values", p.name()),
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
