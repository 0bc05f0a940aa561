//! `poco import zarr`: DP3 / Diffusion Policy replay buffers (zarr format 2) to poco episodes.
//!
//! The layout (DP3's and Diffusion Policy's `ReplayBuffer`): a group with `data/` arrays whose
//! first axis is the global step (`data/point_cloud` `[N, P, 3 | 6]`, `data/state` `[N, D]`,
//! `data/action` `[N, A]`, optionally `data/img` `[N, H, W, 3]` uint8) and `meta/episode_ends`
//! (int64, `[E]`): episode `e` is steps `episode_ends[e−1] .. episode_ends[e]`. Chunks are
//! blosc (lz4 or zstd inside) or zstd compressed; [`zarrs`] decodes them.
//!
//! A [`ZarrMapping`] (TOML, unknown keys refused) says which columns of which array become which
//! poco field, with unit scales and a frame transform. Everything is checked before anything is
//! written — array presence, dtypes, shapes, equal lengths, increasing episode ends — and each
//! episode's values as it is converted (non-finite values name the array, episode, step and
//! column). Episodes are read one at a time (memory: one episode), and written through
//! [`poco_data::EpisodeWriter`], whose file appears only when every episode succeeded.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, UnitQuaternion};
use poco_data::{
    Action, CameraResolution, Episode, EpisodeMeta, EpisodeWriter, Observation, Privileged,
    RgbImage, RobotState, SensorSettings, Step,
};
use poco_types::PointCloud;
use serde::{Deserialize, Serialize};
use zarrs::array::{Array, ArraySubset};
use zarrs::filesystem::FilesystemStore;
use zarrs::metadata::ArrayMetadata;

use crate::common::{
    EpisodeSection, FrameSection, IDENTITY_6D, PlaceholderTactile, check_output, provenance,
    read_mapping, rotation_from_6d, transform_point, transform_rotation, unit_quaternion,
};
use crate::error::{ImportError, Result, input};

/// The mapping of `poco import zarr` (docs/data.md, "Zarr mapping").
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ZarrMapping {
    /// Metadata of every episode.
    pub episode: EpisodeSection,
    /// Input frame → poco's base frame.
    #[serde(default)]
    pub frame: FrameSection,
    /// The episode-boundary array. Default `meta/episode_ends`.
    #[serde(default = "default_episode_ends")]
    pub episode_ends: String,
    /// The point-cloud array and its units.
    #[serde(default)]
    pub point_cloud: PointCloudMap,
    /// Which columns of which array are the robot state.
    pub state: VectorMap,
    /// Which columns of which array are the action.
    pub action: VectorMap,
    /// The front camera, when the store has images (`data/img`).
    pub rgb_front: Option<ImageMap>,
    /// The wrist camera.
    pub rgb_wrist: Option<ImageMap>,
    /// Geometry of the placeholder tactile frames (replay buffers have no touch).
    #[serde(default)]
    pub tactile: PlaceholderTactile,
}

fn default_episode_ends() -> String {
    "meta/episode_ends".to_string()
}

/// `[point_cloud]`: an `[N, P, C]` float array; channels 0–2 are x, y, z, channels 3–5 an
/// optional colour.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PointCloudMap {
    /// The array. Default `data/point_cloud`.
    #[serde(default = "default_points")]
    pub array: String,
    /// Factor from the stored unit to metres (0.001 for millimetres). Default 1.
    #[serde(default = "unit")]
    pub scale: f64,
    /// Whether channels 3–5 are an RGB colour to keep. Default false.
    #[serde(default)]
    pub colors: bool,
    /// Factor that brings the stored colour into `[0, 1]` (1/255 for 0–255 colours). Default 1.
    #[serde(default = "unit")]
    pub color_scale: f64,
}

fn default_points() -> String {
    "data/point_cloud".to_string()
}

fn unit() -> f64 {
    1.0
}

impl Default for PointCloudMap {
    fn default() -> Self {
        Self {
            array: default_points(),
            scale: 1.0,
            colors: false,
            color_scale: 1.0,
        }
    }
}

/// `[state]` or `[action]`: columns of an `[N, D]` float array. A field left out takes a
/// constant (position 0, identity rotation, gripper 0) and the report says so.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VectorMap {
    /// The array (`data/state`, `data/action`).
    pub array: String,
    /// End-effector position.
    pub position: Option<PositionMap>,
    /// End-effector rotation.
    pub rotation: Option<RotationMap>,
    /// Gripper opening (state, metres) or command (action, `[0, 1]`).
    pub gripper: Option<ScalarMap>,
}

/// Three columns that are a position.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PositionMap {
    /// Columns of x, y, z.
    pub columns: [usize; 3],
    /// Factor from the stored unit to metres. Default 1.
    #[serde(default = "unit")]
    pub scale: f64,
}

/// How a rotation is stored.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RotationRepresentation {
    /// Unit quaternion `(x, y, z, w)`: 4 columns.
    QuaternionXyzw,
    /// Unit quaternion `(w, x, y, z)`: 4 columns.
    QuaternionWxyz,
    /// The continuous 6-D representation (first two matrix columns): 6 columns.
    #[serde(rename = "rotation_6d")]
    Rotation6d,
}

impl RotationRepresentation {
    fn columns(self) -> usize {
        match self {
            Self::QuaternionXyzw | Self::QuaternionWxyz => 4,
            Self::Rotation6d => 6,
        }
    }
}

/// Columns that are a rotation.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RotationMap {
    /// The columns, in the representation's order.
    pub columns: Vec<usize>,
    /// The representation.
    pub representation: RotationRepresentation,
}

/// One column that is a scalar: `value = scale · stored + offset`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScalarMap {
    /// The column.
    pub column: usize,
    /// Factor. Default 1.
    #[serde(default = "unit")]
    pub scale: f64,
    /// Offset added after the factor. Default 0.
    #[serde(default)]
    pub offset: f64,
}

/// `[rgb_front]` / `[rgb_wrist]`: an `[N, H, W, 3]` uint8 array.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ImageMap {
    /// The array (`data/img`).
    pub array: String,
}

impl ZarrMapping {
    /// Reads a mapping file; unknown keys, missing sections and bad values are refused by name.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mapping: Self = read_mapping(path)?;
        mapping.check(path)?;
        Ok(mapping)
    }

    /// Parses a mapping from TOML text (`file` names it in errors).
    pub fn from_toml(text: &str, file: impl AsRef<Path>) -> Result<Self> {
        let file = file.as_ref();
        let mapping: Self = toml::from_str(text).map_err(|e| ImportError::Mapping {
            file: file.to_path_buf(),
            message: format!("invalid mapping: {e}"),
        })?;
        mapping.check(file)?;
        Ok(mapping)
    }

    fn check(&self, file: &Path) -> Result<()> {
        let bad = |message: String| ImportError::Mapping {
            file: file.to_path_buf(),
            message,
        };
        self.episode.check(file)?;
        self.frame.isometry(file)?;
        self.tactile.check(file)?;
        for (key, v) in [
            ("point_cloud.scale", self.point_cloud.scale),
            ("point_cloud.color_scale", self.point_cloud.color_scale),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{key} must be positive and finite, got {v}")));
            }
        }
        for (section, map) in [("state", &self.state), ("action", &self.action)] {
            if let Some(p) = &map.position
                && !(p.scale.is_finite() && p.scale > 0.0)
            {
                return Err(bad(format!(
                    "{section}.position.scale must be positive and finite, got {}",
                    p.scale
                )));
            }
            if let Some(r) = &map.rotation
                && r.columns.len() != r.representation.columns()
            {
                return Err(bad(format!(
                    "{section}.rotation: {:?} needs {} columns, got {}",
                    r.representation,
                    r.representation.columns(),
                    r.columns.len()
                )));
            }
            if let Some(g) = &map.gripper
                && !(g.scale.is_finite() && g.offset.is_finite())
            {
                return Err(bad(format!(
                    "{section}.gripper: scale and offset must be finite"
                )));
            }
        }
        if self.action.position.is_none()
            && self.action.rotation.is_none()
            && self.action.gripper.is_none()
        {
            return Err(bad(
                "action maps no field: give at least one of action.position, action.rotation, \
                 action.gripper"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// Options of [`import_zarr`].
#[derive(Clone, Debug)]
pub struct ZarrImportOptions {
    /// The zarr store (a directory, e.g. `metaworld_assembly_expert.zarr`).
    pub store: PathBuf,
    /// The mapping.
    pub mapping: ZarrMapping,
    /// The poco episode file to write.
    pub out: PathBuf,
    /// Replace `out` if it exists.
    pub overwrite: bool,
}

/// One input array as found.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ArrayInfo {
    /// Its path in the store.
    pub name: String,
    /// The zarr v2 dtype (`<f4`, `|u1`, ...).
    pub dtype: String,
    /// Its shape.
    pub shape: Vec<u64>,
    /// Its compressor (`blosc/lz4`, `blosc/zstd`, `zstd`, or `none`).
    pub compressor: String,
}

/// What [`import_zarr`] did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ZarrImportReport {
    /// The file written.
    pub out: PathBuf,
    /// Episodes written.
    pub episodes: usize,
    /// Steps written.
    pub steps: usize,
    /// File size, bytes.
    pub bytes: u64,
    /// The arrays read.
    pub arrays: Vec<ArrayInfo>,
    /// What the mapping left out (constant fields, unread columns).
    pub notes: Vec<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Dtype {
    F32,
    F64,
    U8,
    I32,
    I64,
    U32,
    U64,
}

impl Dtype {
    fn parse(s: &str) -> Option<Self> {
        let body = s.strip_prefix(['<', '>', '|', '='])?;
        Some(match body {
            "f4" => Self::F32,
            "f8" => Self::F64,
            "u1" => Self::U8,
            "i4" => Self::I32,
            "i8" => Self::I64,
            "u4" => Self::U32,
            "u8" => Self::U64,
            _ => return None,
        })
    }

    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }

    fn is_integer(self) -> bool {
        matches!(self, Self::I32 | Self::I64 | Self::U32 | Self::U64)
    }
}

/// An opened array.
struct ZArray {
    name: String,
    array: Array<FilesystemStore>,
    dtype: Dtype,
    shape: Vec<u64>,
    info: ArrayInfo,
}

struct Store {
    path: PathBuf,
    storage: Arc<FilesystemStore>,
}

impl Store {
    fn open(path: &Path) -> Result<Self> {
        if !path.is_dir() {
            return Err(input(
                path,
                "store",
                "not a directory (a zarr store is a directory with .zgroup, data/ and meta/)",
            ));
        }
        if path.join("zarr.json").exists() {
            return Err(input(
                path,
                "store",
                "zarr format 3 store: DP3 and Diffusion Policy write zarr format 2 (.zgroup, \
                 .zarray); convert it or write it with zarr_format=2",
            ));
        }
        let storage = FilesystemStore::new(path)
            .map_err(|e| input(path, "store", format!("cannot open: {e}")))?;
        Ok(Self {
            path: path.to_path_buf(),
            storage: Arc::new(storage),
        })
    }

    fn err(&self, what: &str, message: impl Into<String>) -> ImportError {
        input(&self.path, what, message)
    }

    /// Opens `name` (`data/state`), checking it is a zarr v2 array of a known dtype.
    fn array(&self, name: &str) -> Result<ZArray> {
        let rel = name.trim_matches('/');
        if rel.is_empty() || rel.split('/').any(|c| c == ".." || c == ".") {
            return Err(self.err(name, "not a valid array path inside the store"));
        }
        let dir = self.path.join(rel);
        if !dir.join(".zarray").is_file() {
            let hint = if dir.is_dir() {
                "has no .zarray (a group, or not a zarr format 2 array)"
            } else {
                "is not in the store"
            };
            return Err(self.err(name, hint));
        }
        let array = Array::open(self.storage.clone(), &format!("/{rel}"))
            .map_err(|e| self.err(name, format!("cannot open the array: {e}")))?;
        let ArrayMetadata::V2(meta) = array.metadata() else {
            return Err(self.err(name, "not a zarr format 2 array"));
        };
        let dtype_text = meta.dtype.to_string();
        let dtype = Dtype::parse(&dtype_text).ok_or_else(|| {
            self.err(
                name,
                format!(
                    "dtype {dtype_text} is not supported (float32/float64 values, uint8 \
                     images, int32/int64/uint32/uint64 episode ends)"
                ),
            )
        })?;
        // `blosc/lz4`, `blosc/zstd`, `zstd`, `none`.
        let compressor = meta.compressor.as_ref().map_or_else(
            || "none".to_string(),
            |c| match c.configuration().get("cname").and_then(|v| v.as_str()) {
                Some(inner) => format!("{}/{inner}", c.id()),
                None => c.id().to_string(),
            },
        );
        let shape = array.shape().to_vec();
        let info = ArrayInfo {
            name: name.to_string(),
            dtype: dtype_text,
            shape: shape.clone(),
            compressor,
        };
        Ok(ZArray {
            name: name.to_string(),
            array,
            dtype,
            shape,
            info,
        })
    }
}

impl ZArray {
    /// Rows `rows` of the array, all other axes whole, as `f64` (any numeric dtype).
    fn rows_f64(&self, store: &Store, rows: std::ops::Range<u64>) -> Result<Vec<f64>> {
        let subset = self.subset(rows);
        let e = |err: zarrs::array::ArrayError| {
            store.err(&self.name, format!("cannot read or decode a chunk: {err}"))
        };
        Ok(match self.dtype {
            Dtype::F32 => self
                .array
                .retrieve_array_subset::<Vec<f32>>(&subset)
                .map_err(e)?
                .into_iter()
                .map(f64::from)
                .collect(),
            Dtype::F64 => self
                .array
                .retrieve_array_subset::<Vec<f64>>(&subset)
                .map_err(e)?,
            Dtype::U8 => self
                .array
                .retrieve_array_subset::<Vec<u8>>(&subset)
                .map_err(e)?
                .into_iter()
                .map(f64::from)
                .collect(),
            Dtype::I32 => self
                .array
                .retrieve_array_subset::<Vec<i32>>(&subset)
                .map_err(e)?
                .into_iter()
                .map(f64::from)
                .collect(),
            Dtype::U32 => self
                .array
                .retrieve_array_subset::<Vec<u32>>(&subset)
                .map_err(e)?
                .into_iter()
                .map(f64::from)
                .collect(),
            Dtype::I64 | Dtype::U64 => {
                return Err(store.err(&self.name, "64-bit integers are read as episode ends only"));
            }
        })
    }

    fn rows_u8(&self, store: &Store, rows: std::ops::Range<u64>) -> Result<Vec<u8>> {
        self.array
            .retrieve_array_subset::<Vec<u8>>(&self.subset(rows))
            .map_err(|err| store.err(&self.name, format!("cannot read or decode a chunk: {err}")))
    }

    fn subset(&self, rows: std::ops::Range<u64>) -> ArraySubset {
        let mut ranges = vec![rows];
        ranges.extend(self.shape[1..].iter().map(|&n| 0..n));
        ArraySubset::new_with_ranges(&ranges)
    }

    /// The whole of a 1-D integer array as `i128` (episode ends).
    fn integers(&self, store: &Store) -> Result<Vec<i128>> {
        let subset = self.subset(0..self.shape[0]);
        let e = |err: zarrs::array::ArrayError| {
            store.err(&self.name, format!("cannot read or decode a chunk: {err}"))
        };
        Ok(match self.dtype {
            Dtype::I64 => self
                .array
                .retrieve_array_subset::<Vec<i64>>(&subset)
                .map_err(e)?
                .into_iter()
                .map(i128::from)
                .collect(),
            Dtype::U64 => self
                .array
                .retrieve_array_subset::<Vec<u64>>(&subset)
                .map_err(e)?
                .into_iter()
                .map(i128::from)
                .collect(),
            Dtype::I32 => self
                .array
                .retrieve_array_subset::<Vec<i32>>(&subset)
                .map_err(e)?
                .into_iter()
                .map(i128::from)
                .collect(),
            Dtype::U32 => self
                .array
                .retrieve_array_subset::<Vec<u32>>(&subset)
                .map_err(e)?
                .into_iter()
                .map(i128::from)
                .collect(),
            _ => unreachable!("checked by the caller"),
        })
    }
}

/// A vector section resolved against its array.
struct VectorSource<'a> {
    section: &'static str,
    map: &'a VectorMap,
    array: ZArray,
    width: usize,
}

/// Values of one row read through a vector map.
struct Row<'a> {
    values: &'a [f64],
    array: &'a str,
    episode: usize,
    step: usize,
}

impl Row<'_> {
    fn get(&self, store: &Store, column: usize) -> Result<f64> {
        let v = self.values[column];
        if !v.is_finite() {
            return Err(store.err(
                self.array,
                format!(
                    "episode {} step {}: column {column} is {v} (not finite)",
                    self.episode, self.step
                ),
            ));
        }
        Ok(v)
    }
}

impl VectorSource<'_> {
    /// Position, 6-D rotation and gripper of one row, in poco's frame.
    fn read(
        &self,
        store: &Store,
        row: &Row<'_>,
        frame: &Isometry3<f64>,
    ) -> Result<([f32; 3], [f32; 6], f32)> {
        let position = match &self.map.position {
            Some(p) => {
                let mut v = [0.0; 3];
                for (k, &c) in p.columns.iter().enumerate() {
                    v[k] = row.get(store, c)? * p.scale;
                }
                transform_point(frame, v)
            }
            None => transform_point(frame, [0.0; 3]),
        };
        let rotation = match &self.map.rotation {
            Some(r) => {
                let v: Vec<f64> = r
                    .columns
                    .iter()
                    .map(|&c| row.get(store, c))
                    .collect::<Result<_>>()?;
                let q = match r.representation {
                    RotationRepresentation::QuaternionXyzw => {
                        unit_quaternion([v[0], v[1], v[2], v[3]])
                    }
                    RotationRepresentation::QuaternionWxyz => {
                        unit_quaternion([v[1], v[2], v[3], v[0]])
                    }
                    RotationRepresentation::Rotation6d => {
                        rotation_from_6d([v[0], v[1], v[2], v[3], v[4], v[5]])
                    }
                }
                .map_err(|m| {
                    store.err(
                        row.array,
                        format!(
                            "episode {} step {}: {}.rotation: {m}",
                            row.episode, row.step, self.section
                        ),
                    )
                })?;
                transform_rotation(frame, &q)
            }
            None => {
                if frame.rotation == UnitQuaternion::identity() {
                    IDENTITY_6D
                } else {
                    transform_rotation(frame, &UnitQuaternion::identity())
                }
            }
        };
        let gripper = match &self.map.gripper {
            Some(g) => (g.scale * row.get(store, g.column)? + g.offset) as f32,
            None => 0.0,
        };
        Ok((position, rotation, gripper))
    }

    /// Columns the map reads.
    fn used_columns(&self) -> Vec<usize> {
        let mut used = Vec::new();
        if let Some(p) = &self.map.position {
            used.extend(p.columns);
        }
        if let Some(r) = &self.map.rotation {
            used.extend(&r.columns);
        }
        if let Some(g) = &self.map.gripper {
            used.push(g.column);
        }
        used
    }
}

/// Imports a DP3 / Diffusion Policy zarr replay buffer into a poco episode file.
///
/// Fails — writing nothing — on a missing array, a dtype or shape that does not fit the mapping,
/// arrays of different lengths, episode ends that are empty, not increasing, or do not end at
/// the arrays' length, and non-finite values; the error names the array and the problem.
pub fn import_zarr(options: &ZarrImportOptions) -> Result<ZarrImportReport> {
    let m = &options.mapping;
    check_output(&options.out, options.overwrite)?;
    let store = Store::open(&options.store)?;
    let frame = m.frame.isometry(Path::new("mapping"))?;
    let mut notes = Vec::new();

    // Episode boundaries.
    let ends_array = store.array(&m.episode_ends)?;
    if ends_array.shape.len() != 1 || !ends_array.dtype.is_integer() {
        return Err(store.err(
            &m.episode_ends,
            format!(
                "must be a 1-D integer array, got dtype {} shape {:?}",
                ends_array.info.dtype, ends_array.shape
            ),
        ));
    }
    let ends = ends_array.integers(&store)?;
    if ends.is_empty() {
        return Err(store.err(&m.episode_ends, "is empty: the store holds no episodes"));
    }

    // Points.
    let points = store.array(&m.point_cloud.array)?;
    let need_channels = if m.point_cloud.colors { 6 } else { 3 };
    if !points.dtype.is_float() || points.shape.len() != 3 || points.shape[2] < need_channels {
        return Err(store.err(
            &points.name,
            format!(
                "must be a float array [N, P, {}] (x, y, z{}), got dtype {} shape {:?}",
                if m.point_cloud.colors { "6" } else { "3 or 6" },
                if m.point_cloud.colors {
                    ", r, g, b"
                } else {
                    ""
                },
                points.info.dtype,
                points.shape
            ),
        ));
    }
    if points.shape[1] == 0 {
        return Err(store.err(&points.name, "has 0 points per cloud"));
    }
    if !m.point_cloud.colors && points.shape[2] >= 6 {
        notes.push(format!(
            "{}: channels 3..{} (colour) not imported (point_cloud.colors = false)",
            points.name, points.shape[2]
        ));
    }

    // State and action.
    let mut vectors = Vec::new();
    for (section, map) in [("state", &m.state), ("action", &m.action)] {
        let array = store.array(&map.array)?;
        if !array.dtype.is_float() || array.shape.len() != 2 {
            return Err(store.err(
                &array.name,
                format!(
                    "{section} must be a float array [N, D], got dtype {} shape {:?}",
                    array.info.dtype, array.shape
                ),
            ));
        }
        let width = array.shape[1] as usize;
        let source = VectorSource {
            section,
            map,
            array,
            width,
        };
        let used = source.used_columns();
        if let Some(&c) = used.iter().find(|&&c| c >= width) {
            return Err(store.err(
                &source.array.name,
                format!("{section} maps column {c}, the array has {width} columns"),
            ));
        }
        let unused: Vec<String> = (0..width)
            .filter(|c| !used.contains(c))
            .map(|c| c.to_string())
            .collect();
        if !unused.is_empty() {
            notes.push(format!(
                "{}: columns {} not imported",
                source.array.name,
                unused.join(", ")
            ));
        }
        for (field, mapped) in [
            ("position", map.position.is_some()),
            ("rotation", map.rotation.is_some()),
            ("gripper", map.gripper.is_some()),
        ] {
            if !mapped {
                notes.push(format!("{section}.{field} not mapped: constant"));
            }
        }
        vectors.push(source);
    }

    // Images.
    let mut cameras = Vec::new();
    for (field, map) in [("rgb_front", &m.rgb_front), ("rgb_wrist", &m.rgb_wrist)] {
        let Some(map) = map else { continue };
        let array = store.array(&map.array)?;
        if array.dtype != Dtype::U8 || array.shape.len() != 4 || array.shape[3] != 3 {
            return Err(store.err(
                &array.name,
                format!(
                    "{field} must be a uint8 array [N, H, W, 3], got dtype {} shape {:?}",
                    array.info.dtype, array.shape
                ),
            ));
        }
        if array.shape[1] == 0 || array.shape[2] == 0 {
            return Err(store.err(&array.name, "images are empty (H or W is 0)"));
        }
        cameras.push((field, array));
    }

    // Lengths and boundaries.
    let n = points.shape[0];
    let mut all: Vec<&ZArray> = vec![&points];
    all.extend(vectors.iter().map(|v| &v.array));
    all.extend(cameras.iter().map(|(_, a)| a));
    for a in &all {
        if a.shape[0] != n {
            return Err(store.err(
                &a.name,
                format!(
                    "has {} steps, {} has {n}: the data arrays must have the same length",
                    a.shape[0], points.name
                ),
            ));
        }
    }
    let mut previous = 0i128;
    for (e, &end) in ends.iter().enumerate() {
        if end <= previous {
            return Err(store.err(
                &m.episode_ends,
                format!(
                    "entry {e} is {end}, not greater than the previous end {previous}: episode \
                     ends must be strictly increasing and positive"
                ),
            ));
        }
        if end > i128::from(n) {
            return Err(store.err(
                &m.episode_ends,
                format!("entry {e} is {end}, past the {n} steps of the data arrays"),
            ));
        }
        previous = end;
    }
    if previous != i128::from(n) {
        return Err(store.err(
            &m.episode_ends,
            format!(
                "the last episode ends at {previous} but the data arrays have {n} steps: steps \
                 {previous}..{n} belong to no episode"
            ),
        ));
    }

    let resolution = |a: &ZArray| CameraResolution {
        width: a.shape[2] as usize,
        height: a.shape[1] as usize,
    };
    let camera = |field: &str| {
        cameras
            .iter()
            .find(|(f, _)| *f == field)
            .map(|(_, a)| resolution(a))
    };
    let sensors = SensorSettings {
        num_points: points.shape[1] as usize,
        point_colors: m.point_cloud.colors,
        rgb_front: camera("rgb_front"),
        rgb_wrist: camera("rgb_wrist"),
        tactile: m.tactile.spec(),
        // Replay buffers hold no force/torque.
        wrench: false,
    };
    let mut arrays = vec![ends_array.info.clone()];
    arrays.extend(all.iter().map(|a| a.info.clone()));
    notes.push("tactile: placeholder frames (the store has no touch)".to_string());

    let mut writer = EpisodeWriter::create(&options.out)?;
    let tactile = m.tactile.frame();
    let dt = 1.0 / m.episode.control_rate_hz;
    let mut start = 0u64;
    let mut steps_total = 0usize;
    for (e, &end) in ends.iter().enumerate() {
        let end = end as u64;
        let rows = start..end;
        let len = (end - start) as usize;
        let cloud_values = points.rows_f64(&store, rows.clone())?;
        let vector_values: Vec<Vec<f64>> = vectors
            .iter()
            .map(|v| v.array.rows_f64(&store, rows.clone()))
            .collect::<Result<_>>()?;
        let image_values: Vec<Vec<u8>> = cameras
            .iter()
            .map(|(_, a)| a.rows_u8(&store, rows.clone()))
            .collect::<Result<_>>()?;
        let p = points.shape[1] as usize;
        let c = points.shape[2] as usize;
        let mut steps = Vec::with_capacity(len);
        for i in 0..len {
            let cloud = &cloud_values[i * p * c..(i + 1) * p * c];
            let mut xyz = Vec::with_capacity(p);
            let mut rgb = m.point_cloud.colors.then(|| Vec::with_capacity(p));
            for k in 0..p {
                let v = &cloud[k * c..(k + 1) * c];
                if let Some(j) = v[..need_channels as usize]
                    .iter()
                    .position(|x| !x.is_finite())
                {
                    return Err(store.err(
                        &points.name,
                        format!(
                            "episode {e} step {i}: point {k} channel {j} is {} (not finite)",
                            v[j]
                        ),
                    ));
                }
                let s = m.point_cloud.scale;
                xyz.push(transform_point(&frame, [v[0] * s, v[1] * s, v[2] * s]));
                if let Some(rgb) = &mut rgb {
                    let cs = m.point_cloud.color_scale;
                    rgb.push([(v[3] * cs) as f32, (v[4] * cs) as f32, (v[5] * cs) as f32]);
                }
            }
            let mut parts = Vec::with_capacity(2);
            for (source, values) in vectors.iter().zip(&vector_values) {
                let row = Row {
                    values: &values[i * source.width..(i + 1) * source.width],
                    array: &source.array.name,
                    episode: e,
                    step: i,
                };
                parts.push(source.read(&store, &row, &frame)?);
            }
            let ((sp, sr, sg), (ap, ar, ag)) = (parts[0], parts[1]);
            let mut rgb_front = None;
            let mut rgb_wrist = None;
            for ((field, a), values) in cameras.iter().zip(&image_values) {
                let (h, w) = (a.shape[1] as usize, a.shape[2] as usize);
                let image = RgbImage {
                    width: w,
                    height: h,
                    data: values[i * h * w * 3..(i + 1) * h * w * 3].to_vec(),
                };
                if *field == "rgb_front" {
                    rgb_front = Some(image);
                } else {
                    rgb_wrist = Some(image);
                }
            }
            steps.push(Step {
                observation: Observation {
                    time_s: i as f64 * dt,
                    point_cloud: PointCloud {
                        points: xyz,
                        colors: rgb,
                    },
                    rgb_front,
                    rgb_wrist,
                    tactile: tactile.clone(),
                    state: RobotState {
                        ee_position: sp,
                        ee_rotation_6d: sr,
                        gripper_opening: sg,
                    },
                    wrench: None,
                    privileged: Privileged::default(),
                },
                action: Action {
                    ee_position: ap,
                    ee_rotation_6d: ar,
                    gripper: ag,
                },
            });
        }
        let episode = Episode {
            meta: EpisodeMeta {
                task: m.episode.task.clone(),
                seed: m.episode.first_seed.wrapping_add(e as u64),
                success: m.episode.success,
                control_rate_hz: m.episode.control_rate_hz,
                expert: m.episode.expert.clone(),
                sensors: sensors.clone(),
                extra: provenance("zarr", &options.store, true),
            },
            steps,
        };
        writer.write_episode(&episode)?;
        steps_total += len;
        start = end;
    }
    let report = writer.finish()?;
    Ok(ZarrImportReport {
        out: report.path,
        episodes: report.count,
        steps: steps_total,
        bytes: report.bytes,
        arrays,
        notes,
    })
}
