//! Errors of a trained in-hand pose estimator on a demonstration file, per axis and against the
//! contact gate's decision — on episodes it never saw when the file was recorded with other
//! seeds (e.g. `poco collect --seed 100000`).
//!
//! ```sh
//! cargo run --release -p poco-eval --example pose_errors -- runs/pose data/plug-heldout.mcap
//! ```
//!
//! Prints a readable table and, on its last line, the same numbers as JSON.

use poco_data::EpisodeReader;
use poco_eval::dataset::quantize_unit;
use poco_tactile::PoseFrontEnd;
use poco_tactile::quat_exp;

#[derive(Default)]
struct Acc {
    n: usize,
    axis: [f64; 6],
    trans: Vec<f64>,
    rot: Vec<f64>,
}

impl Acc {
    fn push(&mut self, pred: &[f64; 6], label: &[f64; 6]) {
        self.n += 1;
        for k in 0..3 {
            self.axis[k] += (pred[k] - label[k]).abs() * 1e3;
            // Rotation-vector components (full angle), degrees.
            self.axis[3 + k] +=
                2.0 * (pred[3 + k] - label[3 + k]).abs() * 180.0 / std::f64::consts::PI;
        }
        let dt = ((pred[0] - label[0]).powi(2)
            + (pred[1] - label[1]).powi(2)
            + (pred[2] - label[2]).powi(2))
        .sqrt();
        self.trans.push(dt * 1e3);
        let v = |a: &[f64; 6]| nalgebra::Vector3::new(a[3], a[4], a[5]);
        self.rot.push(
            quat_exp(&v(pred))
                .angle_to(&quat_exp(&v(label)))
                .to_degrees(),
        );
    }

    /// The summary of the samples so far (means and medians are `None` without samples).
    fn summary(&self) -> Summary {
        let n = self.n.max(1) as f64;
        Summary {
            samples: self.n,
            translation_mm_mean: mean(&self.trans),
            translation_mm_median: median(&self.trans),
            rotation_deg_mean: mean(&self.rot),
            rotation_deg_median: median(&self.rot),
            per_axis_abs: self.axis.map(|x| x / n),
        }
    }
}

/// Errors over one group of frames: translation in mm, rotation in degrees; per axis the mean
/// absolute error of `[tx, ty, tz]` (mm) and of the rotation-vector components (degrees).
#[derive(serde::Serialize)]
struct Summary {
    samples: usize,
    translation_mm_mean: Option<f64>,
    translation_mm_median: Option<f64>,
    rotation_deg_mean: Option<f64>,
    rotation_deg_median: Option<f64>,
    per_axis_abs: [f64; 6],
}

impl Summary {
    fn row(&self, name: &str) -> String {
        let f = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.2}"));
        let a = &self.per_axis_abs;
        format!(
            "| {name} | {} | {} / {} | {} / {} | {:.2} {:.2} {:.2} | {:.2} {:.2} {:.2} |",
            self.samples,
            f(self.translation_mm_mean),
            f(self.translation_mm_median),
            f(self.rotation_deg_mean),
            f(self.rotation_deg_median),
            a[0],
            a[1],
            a[2],
            a[3],
            a[4],
            a[5],
        )
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn median(v: &[f64]) -> Option<f64> {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    s.get(s.len() / 2).copied()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        return Err("usage: pose_errors POSE_DIR DATA.mcap".into());
    }
    let front = PoseFrontEnd::load(&args[1])?;
    let scale = front.estimator().config().label_scale;
    let s = front.image_size();
    let (mut all, mut gated_in, mut gated_out) = (Acc::default(), Acc::default(), Acc::default());
    let (mut false_contact, mut no_contact) = (0usize, 0usize);
    for episode in EpisodeReader::open(&args[2])? {
        let episode = episode?;
        let mut bytes = Vec::new();
        for step in &episode.steps {
            for r in [
                &step.observation.tactile.left,
                &step.observation.tactile.right,
            ] {
                if r.image.width != s || r.image.height != s {
                    return Err(format!(
                        "tactile images are {}×{}, the estimator takes {s}×{s}",
                        r.image.width, r.image.height
                    )
                    .into());
                }
                bytes.extend(r.image.data.iter().map(|&v| quantize_unit(v)));
            }
        }
        let inputs = front.pose_inputs_u8(&bytes, episode.steps.len())?;
        for (step, row) in episode.steps.iter().zip(inputs.chunks_exact(7)) {
            let p = &step.observation.privileged;
            let gate = row[6] > 0.5;
            if !(p.finger_contact[0] && p.finger_contact[1]) {
                no_contact += 1;
                false_contact += usize::from(gate);
                continue;
            }
            let pred: [f64; 6] = std::array::from_fn(|k| {
                let unit = if k < 3 {
                    scale.translation_per_metre
                } else {
                    scale.rotation_per_radian
                };
                f64::from(row[k]) / f64::from(unit)
            });
            let label: [f64; 6] = std::array::from_fn(|k| f64::from(p.in_hand_pose[k]));
            all.push(&pred, &label);
            if gate {
                gated_in.push(&pred, &label)
            } else {
                gated_out.push(&pred, &label)
            }
        }
    }
    println!("pose estimator {} on {}", args[1], args[2]);
    println!(
        "| frames (both pads in contact) | n | translation mm mean / median | rotation ° mean / median | |Δt| x y z (mm) | |Δr| x y z (°) |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    let (all, gated_in, gated_out) = (all.summary(), gated_in.summary(), gated_out.summary());
    println!("{}", all.row("all"));
    println!("{}", gated_in.row("gate says contact"));
    println!("{}", gated_out.row("gate says no contact"));
    println!("gate on frames without contact: {false_contact} of {no_contact} say contact");
    println!(
        "{}",
        serde_json::json!({
            "all": all,
            "gate_contact": gated_in,
            "gate_no_contact": gated_out,
            "no_contact_frames": no_contact,
            "no_contact_gate_on": false_contact,
        })
    );
    Ok(())
}
