//! Deterministic synthetic episodes and pose sequences for tests, examples and benchmarks.
//!
//! The values are pseudo-random (seeded, reproducible) and carry awkward floats — `-0.0`,
//! subnormals, values near `f32::MAX` — so round-trip tests exercise the encoding; they are not
//! physically meaningful. Tactile intensities stay in `[0, 1]`, times increase at the control rate.

use std::collections::BTreeMap;

use poco_types::{
    Action, MarkerField, ObjectPose, Observation, PointCloud, PoseSample, Privileged, RgbImage,
    RobotState, SensorSpec, Step, TactileFrame, TactileImage, TactileReading, Wrench,
};

use crate::episode::{
    CameraResolution, Episode, EpisodeMeta, PoseSequence, PoseSequenceMeta, SensorSettings,
};

/// Sizes of synthetic data. [`Default`] is tiny (fast tests); [`SyntheticSpec::paper`] has the
/// paper's sizes (512 points, 84×84 tactile images and cameras, 11×11 markers).
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticSpec {
    /// Points per cloud.
    pub num_points: usize,
    /// Whether points carry colours.
    pub point_colors: bool,
    /// Resolution of both RGB cameras, `None` for no cameras.
    pub cameras: Option<CameraResolution>,
    /// Tactile sensor geometry.
    pub tactile: SensorSpec,
    /// Whether steps carry a wrist wrench. Default false: the random draws, and so the
    /// episodes, are then exactly those of the synthetic episodes before the wrench existed.
    pub wrench: bool,
}

impl Default for SyntheticSpec {
    fn default() -> Self {
        Self {
            num_points: 16,
            point_colors: true,
            cameras: Some(CameraResolution {
                width: 5,
                height: 4,
            }),
            tactile: SensorSpec {
                gel_width_mm: 18.0,
                gel_height_mm: 14.0,
                image_width: 6,
                image_height: 5,
                marker_rows: 3,
                marker_cols: 4,
            },
            wrench: false,
        }
    }
}

impl SyntheticSpec {
    /// The paper's sizes: 512 points without colour, two 84×84 cameras, 84×84 tactile images,
    /// 11×11 markers on a 20 × 20 mm gel.
    pub fn paper() -> Self {
        Self {
            num_points: 512,
            point_colors: false,
            cameras: Some(CameraResolution {
                width: 84,
                height: 84,
            }),
            tactile: SensorSpec {
                gel_width_mm: 20.0,
                gel_height_mm: 20.0,
                image_width: 84,
                image_height: 84,
                marker_rows: 11,
                marker_cols: 11,
            },
            wrench: false,
        }
    }

    /// The sensor settings episodes of this spec carry.
    pub fn sensors(&self) -> SensorSettings {
        SensorSettings {
            num_points: self.num_points,
            point_colors: self.point_colors,
            rgb_front: self.cameras,
            rgb_wrist: self.cameras,
            tactile: self.tactile.clone(),
            wrench: self.wrench,
        }
    }
}

/// SplitMix64: tiny, seedable, good enough for fixtures.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 24 random bits.
    fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }

    /// Mostly ordinary values, sometimes an awkward one.
    fn value(&mut self) -> f32 {
        match self.next_u64() % 16 {
            0 => -0.0,
            1 => f32::from_bits(1 + (self.next_u64() % 1000) as u32), // subnormal
            2 => f32::MAX / (1.0 + self.unit()),
            3 => f32::MIN_POSITIVE,
            _ => self.range(-2.0, 2.0),
        }
    }

    fn array<const N: usize>(&mut self) -> [f32; N] {
        std::array::from_fn(|_| self.value())
    }
}

fn tactile_reading(rng: &mut Rng, spec: &SensorSpec) -> TactileReading {
    let n = 3 * spec.image_width * spec.image_height;
    let data = (0..n)
        .map(|i| match i % 11 {
            0 => 0.0,
            1 => 1.0,
            _ => rng.unit(),
        })
        .collect();
    let count = spec.marker_rows * spec.marker_cols;
    let reference: Vec<[f32; 2]> = (0..count)
        .map(|i| {
            let (r, c) = (i / spec.marker_cols, i % spec.marker_cols);
            [
                (c as f32 + 0.5) * spec.gel_width_mm / spec.marker_cols as f32,
                (r as f32 + 0.5) * spec.gel_height_mm / spec.marker_rows as f32,
            ]
        })
        .collect();
    let current = reference
        .iter()
        .map(|p| [p[0] + rng.range(-0.3, 0.3), p[1] + rng.range(-0.3, 0.3)])
        .collect();
    TactileReading {
        image: TactileImage {
            width: spec.image_width,
            height: spec.image_height,
            data,
        },
        markers: MarkerField {
            rows: spec.marker_rows,
            cols: spec.marker_cols,
            reference,
            current,
        },
    }
}

fn tactile_frame(rng: &mut Rng, spec: &SensorSpec) -> TactileFrame {
    TactileFrame {
        left: tactile_reading(rng, spec),
        right: tactile_reading(rng, spec),
    }
}

fn rgb(rng: &mut Rng, res: CameraResolution) -> RgbImage {
    RgbImage {
        width: res.width,
        height: res.height,
        data: (0..res.width * res.height * 3)
            .map(|_| (rng.next_u64() & 0xFF) as u8)
            .collect(),
    }
}

/// An episode of `steps` steps at 10 Hz with the default (tiny) [`SyntheticSpec`].
pub fn synthetic_episode(seed: u64, steps: usize) -> Episode {
    synthetic_episode_with(&SyntheticSpec::default(), seed, steps)
}

/// An episode of `steps` steps at 10 Hz with the given sizes.
pub fn synthetic_episode_with(spec: &SyntheticSpec, seed: u64, steps: usize) -> Episode {
    let mut rng = Rng(seed ^ 0x005E_ED0F_E915_0DE5);
    let meta = EpisodeMeta {
        task: "synthetic".into(),
        seed,
        success: seed % 3 != 2,
        control_rate_hz: 10.0,
        expert: "synthetic-expert".into(),
        sensors: spec.sensors(),
        extra: BTreeMap::from([("generator".to_string(), "poco_data::testing".to_string())]),
    };
    let steps = (0..steps)
        .map(|i| {
            let points = (0..spec.num_points).map(|_| rng.array::<3>()).collect();
            let colors = spec.point_colors.then(|| {
                (0..spec.num_points)
                    .map(|_| [rng.unit(), rng.unit(), rng.unit()])
                    .collect()
            });
            let observation = Observation {
                time_s: i as f64 * 0.1,
                point_cloud: PointCloud { points, colors },
                rgb_front: spec.cameras.map(|r| rgb(&mut rng, r)),
                rgb_wrist: spec.cameras.map(|r| rgb(&mut rng, r)),
                tactile: tactile_frame(&mut rng, &spec.tactile),
                state: RobotState {
                    ee_position: rng.array(),
                    ee_rotation_6d: rng.array(),
                    gripper_opening: rng.value(),
                },
                wrench: spec.wrench.then(|| Wrench {
                    force: rng.array(),
                    torque: rng.array(),
                }),
                privileged: Privileged {
                    object_poses: vec![
                        ObjectPose {
                            name: "plug".into(),
                            position: rng.array(),
                            orientation: rng.array(),
                        },
                        ObjectPose {
                            name: "socket".into(),
                            position: rng.array(),
                            orientation: [0.0, 0.0, 0.0, 1.0],
                        },
                    ],
                    in_hand_pose: rng.array(),
                    finger_contact: [i % 2 == 0, i % 3 == 0],
                },
            };
            Step {
                observation,
                action: Action {
                    ee_position: rng.array(),
                    ee_rotation_6d: rng.array(),
                    gripper: rng.unit(),
                },
            }
        })
        .collect();
    Episode { meta, steps }
}

/// A pose sequence of `samples` samples at 10 Hz with the default tactile geometry.
pub fn synthetic_pose_sequence(seed: u64, samples: usize) -> PoseSequence {
    let spec = SyntheticSpec::default();
    let mut rng = Rng(seed ^ 0x0905_35E9_0E4C_E000);
    PoseSequence {
        meta: PoseSequenceMeta {
            task: "synthetic".into(),
            seed,
            object: "plug".into(),
            sample_rate_hz: 10.0,
            generator: "synthetic-grasps".into(),
            tactile: spec.tactile.clone(),
            extra: BTreeMap::new(),
        },
        samples: (0..samples)
            .map(|i| PoseSample {
                time_s: i as f64 * 0.1,
                tactile: tactile_frame(&mut rng, &spec.tactile),
                in_hand_pose: rng.array(),
                finger_contact: [i % 2 == 1, true],
            })
            .collect(),
    }
}

/// The Python interpreter of the interop tests (tests that check poco's files against the
/// ecosystem's own Python tools), found by the policy in docs/data.md, "Interop tests":
///
/// - `POCO_SKIP_INTEROP=1`: `Ok(None)`, after printing a note: the caller skips;
/// - `POCO_PYTHON=/path/to/python`: that interpreter;
/// - otherwise `scripts/interop-venv.sh` is run (once per process; it locks against other
///   processes) and its venv's interpreter is used.
///
/// The interpreter must import every module of `modules`; when it cannot, or no interpreter
/// can be set up, the error says how to fix it. It is an error, not a skip: a test never passes
/// because something is missing.
pub fn interop_python(modules: &[&str]) -> Result<Option<std::path::PathBuf>, String> {
    use std::path::PathBuf;
    use std::process::Command;
    use std::sync::OnceLock;

    if std::env::var("POCO_SKIP_INTEROP").is_ok_and(|v| v == "1") {
        eprintln!(
            "note: POCO_SKIP_INTEROP=1: skipping this Python interop test (needs {})",
            modules.join(", ")
        );
        return Ok(None);
    }
    let python = match std::env::var_os("POCO_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => {
            static VENV: OnceLock<Result<PathBuf, String>> = OnceLock::new();
            VENV.get_or_init(|| {
                let script =
                    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scripts/interop-venv.sh");
                let out = Command::new("bash")
                    .arg(&script)
                    .output()
                    .map_err(|e| format!("cannot run bash {}: {e}", script.display()))?;
                if !out.status.success() {
                    return Err(format!(
                        "{} failed ({}):\n{}",
                        script.display(),
                        out.status,
                        String::from_utf8_lossy(&out.stderr)
                    ));
                }
                let stdout = String::from_utf8_lossy(&out.stdout);
                match stdout.lines().last() {
                    Some(line) if !line.trim().is_empty() => Ok(PathBuf::from(line.trim())),
                    _ => Err(format!("{} printed no interpreter path", script.display())),
                }
            })
            .clone()
            .map_err(|e| format!("{e}\n{}", interop_fix()))?
        }
    };
    let import = format!("import {}", modules.join(", "));
    let out = Command::new(&python)
        .args(["-c", &import])
        .output()
        .map_err(|e| format!("cannot run {}: {e}\n{}", python.display(), interop_fix()))?;
    if !out.status.success() {
        return Err(format!(
            "{} cannot `{import}`:\n{}\n{}",
            python.display(),
            String::from_utf8_lossy(&out.stderr).trim_end(),
            interop_fix()
        ));
    }
    Ok(Some(python))
}

fn interop_fix() -> &'static str {
    "fix: install python3 with venv and pip and let the test create target/interop-venv \
     (scripts/interop-venv.sh), or point POCO_PYTHON at an interpreter with the packages of \
     scripts/interop-requirements.txt, or set POCO_SKIP_INTEROP=1 to skip the interop tests \
     on purpose"
}
