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
use poco_eval::pose::PoseFrontEnd;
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

    fn mean(v: &[f64]) -> f64 {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }

    fn median(v: &[f64]) -> f64 {
        if v.is_empty() {
            return f64::NAN;
        }
        let mut s = v.to_vec();
        s.sort_by(|a, b| a.total_cmp(b));
        s[s.len() / 2]
    }

    fn json(&self) -> String {
        let n = self.n.max(1) as f64;
        let a: Vec<String> = self.axis.iter().map(|x| format!("{:.4}", x / n)).collect();
        format!(
            "{{\"samples\":{},\"translation_mm_mean\":{:.4},\"translation_mm_median\":{:.4},\"rotation_deg_mean\":{:.4},\"rotation_deg_median\":{:.4},\"per_axis_abs\":[{}]}}",
            self.n,
            Self::mean(&self.trans),
            Self::median(&self.trans),
            Self::mean(&self.rot),
            Self::median(&self.rot),
            a.join(",")
        )
    }

    fn row(&self, name: &str) -> String {
        let n = self.n.max(1) as f64;
        format!(
            "| {name} | {} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} {:.2} {:.2} | {:.2} {:.2} {:.2} |",
            self.n,
            Self::mean(&self.trans),
            Self::median(&self.trans),
            Self::mean(&self.rot),
            Self::median(&self.rot),
            self.axis[0] / n,
            self.axis[1] / n,
            self.axis[2] / n,
            self.axis[3] / n,
            self.axis[4] / n,
            self.axis[5] / n,
        )
    }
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
        let inputs = front.pose_inputs(&bytes, episode.steps.len())?;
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
    println!("{}", all.row("all"));
    println!("{}", gated_in.row("gate says contact"));
    println!("{}", gated_out.row("gate says no contact"));
    println!("gate on frames without contact: {false_contact} of {no_contact} say contact");
    println!(
        "{{\"all\":{},\"gate_contact\":{},\"gate_no_contact\":{},\"no_contact_frames\":{no_contact},\"no_contact_gate_on\":{false_contact}}}",
        all.json(),
        gated_in.json(),
        gated_out.json()
    );
    Ok(())
}
