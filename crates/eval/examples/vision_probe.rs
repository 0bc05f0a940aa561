//! Vision probe: can what DP3 sees after the grasp (point cloud + robot state) tell the in-hand
//! pose? A DP3 PointNet + state MLP + regression head, trained on the grasped frames of one
//! demonstration file to the in-hand pose label, evaluated on another file's (held-out seeds).
//! Its error next to the tactile estimator's (`pose_errors`) says whether the task tests touch.
//!
//! ```sh
//! cargo run --release -p poco-eval --example vision_probe -- data/plug.mcap data/plug-heldout.mcap [STEPS] [--no-state]
//! ```
//!
//! `--no-state` zeroes the robot state: while carrying, the expert has already turned the TCP
//! to cancel the grasp tilt, so the recorded TCP rotation states the tilt — an answer a policy
//! in closed loop does not get (its TCP rotation is its own choice). The cloud alone is what
//! vision contributes.
//!
//! Prints the held-out errors (and those of predicting the training mean, the no-information
//! baseline) and, on its last line, the same numbers as JSON.

use poco_data::EpisodeReader;
use poco_eval::dataset::AffineNormalizer;
use poco_pointcloud::{PointCloudEncoder, PointNetConfig, PointNetEncoder, StateMlp};
use poco_tensor::nn::{Linear, Module};
use poco_tensor::optim::{AdamW, AdamWConfig, LrSchedule};
use poco_tensor::{ParamStore, Rng, Tensor};

/// Label scale: centimetres and tenths of a radian (the pose estimator's default units).
const T_SCALE: f32 = 100.0;
const R_SCALE: f32 = 10.0;

struct Frames {
    points: Vec<f32>,
    state: Vec<f32>,
    labels: Vec<f32>,
    n: usize,
    np: usize,
}

fn read(path: &str) -> Result<Frames, Box<dyn std::error::Error>> {
    let mut f = Frames {
        points: Vec::new(),
        state: Vec::new(),
        labels: Vec::new(),
        n: 0,
        np: 0,
    };
    for episode in EpisodeReader::open(path)? {
        let episode = episode?;
        for step in &episode.steps {
            let o = &step.observation;
            if !(o.privileged.finger_contact[0] && o.privileged.finger_contact[1]) {
                continue;
            }
            let xyz = o.point_cloud.xyz_flat();
            if f.np == 0 {
                f.np = xyz.len() / 3;
            } else if f.np * 3 != xyz.len() {
                return Err(format!("{path}: clouds of different sizes").into());
            }
            f.points.extend(xyz);
            f.state.extend(o.state.to_vector());
            for (k, v) in o.privileged.in_hand_pose.iter().enumerate() {
                f.labels.push(v * if k < 3 { T_SCALE } else { R_SCALE });
            }
            f.n += 1;
        }
    }
    if f.n == 0 {
        return Err(format!("{path}: no frame with both pads in contact").into());
    }
    Ok(f)
}

struct Probe {
    points: PointNetEncoder,
    state: StateMlp,
    hidden: Linear,
    out: Linear,
}

impl Probe {
    fn forward(
        &self,
        points: &Tensor,
        state: &Tensor,
    ) -> Result<Tensor, Box<dyn std::error::Error>> {
        let f = Tensor::concat(
            &[&self.points.encode(points)?, &self.state.forward(state)?],
            1,
        )?;
        Ok(self.out.forward(&self.hidden.forward(&f)?.relu()?)?)
    }
}

fn batch(
    f: &Frames,
    idx: &[usize],
) -> Result<(Tensor, Tensor, Tensor), Box<dyn std::error::Error>> {
    let (mut p, mut s, mut l) = (Vec::new(), Vec::new(), Vec::new());
    for &i in idx {
        p.extend_from_slice(&f.points[i * f.np * 3..(i + 1) * f.np * 3]);
        s.extend_from_slice(&f.state[i * 10..(i + 1) * 10]);
        l.extend_from_slice(&f.labels[i * 6..(i + 1) * 6]);
    }
    let b = idx.len();
    Ok((
        Tensor::from_vec(p, &[b, f.np, 3])?,
        Tensor::from_vec(s, &[b, 10])?,
        Tensor::from_vec(l, &[b, 6])?,
    ))
}

/// Mean absolute error per label dimension (mm, then rotation-vector degrees) and the mean
/// translation / rotation-angle errors (the rotation angle of `exp(l̂)·exp(l)⁻¹`).
fn errors(pred: &[f32], labels: &[f32]) -> ([f64; 6], f64, f64) {
    let n = labels.len() / 6;
    let mut axis = [0.0f64; 6];
    let (mut t, mut r) = (0.0, 0.0);
    for i in 0..n {
        let p = &pred[6 * i..6 * i + 6];
        let l = &labels[6 * i..6 * i + 6];
        let mut dt = 0.0;
        for k in 0..3 {
            let d = f64::from(p[k] - l[k]) / f64::from(T_SCALE) * 1e3;
            axis[k] += d.abs();
            dt += d * d;
        }
        t += dt.sqrt();
        let v = |a: &[f32]| {
            nalgebra::Vector3::new(
                f64::from(a[3]) / f64::from(R_SCALE),
                f64::from(a[4]) / f64::from(R_SCALE),
                f64::from(a[5]) / f64::from(R_SCALE),
            )
        };
        for k in 0..3 {
            axis[3 + k] += (2.0 * (v(p)[k] - v(l)[k])).abs().to_degrees();
        }
        r += poco_tactile::quat_exp(&v(p))
            .angle_to(&poco_tactile::quat_exp(&v(l)))
            .to_degrees();
    }
    for a in &mut axis {
        *a /= n as f64;
    }
    (axis, t / n as f64, r / n as f64)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: vision_probe TRAIN.mcap HELDOUT.mcap [STEPS]".into());
    }
    let no_state = args.iter().any(|a| a == "--no-state");
    let steps: usize = args
        .get(3)
        .filter(|a| !a.starts_with("--"))
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(2000);
    let mut train = read(&args[1])?;
    let mut test = read(&args[2])?;
    if no_state {
        train.state.iter_mut().for_each(|v| *v = 0.0);
        test.state.iter_mut().for_each(|v| *v = 0.0);
    }
    if test.np != train.np {
        return Err("the two files' clouds differ in size".into());
    }
    // DP3's min–max normalisation, fitted on the training frames.
    let pn = AffineNormalizer::fit("points", &train.points, 3)?;
    let sn = AffineNormalizer::fit("state", &train.state, 10)?;
    for f in [&mut train, &mut test] {
        pn.normalize_in_place(&mut f.points);
        sn.normalize_in_place(&mut f.state);
    }
    let store = ParamStore::new(0);
    let vb = store.root();
    let probe = Probe {
        points: PointNetEncoder::new(&vb.pp("points"), PointNetConfig::default())?,
        state: StateMlp::new(&vb.pp("state"), 10, 64, 64)?,
        hidden: Linear::new(&vb.pp("hidden"), 128, 128)?,
        out: Linear::new(&vb.pp("out"), 128, 6)?,
    };
    let mut opt = AdamW::new(
        store.trainable(),
        AdamWConfig {
            lr: 1e-3,
            weight_decay: 1e-4,
            ..AdamWConfig::default()
        },
    )?;
    let schedule = LrSchedule::cosine_with_warmup(1e-3, 100, steps as u64)?;
    let mut rng = Rng::new(0);
    let bs = 64;
    let mut order = rng.permutation(train.n);
    let mut at = 0;
    println!(
        "vision probe: {} training frames, {} held-out frames, {} points, {steps} steps, robot state {}",
        train.n,
        test.n,
        train.np,
        if no_state { "zeroed" } else { "included" }
    );
    for step in 0..steps {
        if at + bs > order.len() {
            order = rng.permutation(train.n);
            at = 0;
        }
        let (p, s, l) = batch(&train, &order[at..at + bs])?;
        at += bs;
        opt.set_lr(schedule.lr(step as u64))?;
        let loss = probe.forward(&p, &s)?.mse_loss(&l)?;
        if step % 250 == 0 || step + 1 == steps {
            eprintln!("step {step}/{steps} loss {:.4}", loss.item()?);
        }
        let grads = loss.backward()?;
        opt.step(&grads)?;
    }
    let mut pred = Vec::with_capacity(test.n * 6);
    let all: Vec<usize> = (0..test.n).collect();
    for chunk in all.chunks(256) {
        let (p, s, _) = batch(&test, chunk)?;
        let out = poco_tensor::no_grad(|| probe.forward(&p, &s))?;
        pred.extend_from_slice(out.data());
    }
    let mut mean = [0.0f32; 6];
    for row in train.labels.chunks_exact(6) {
        for k in 0..6 {
            mean[k] += row[k] / train.n as f32;
        }
    }
    let prior: Vec<f32> = (0..test.n).flat_map(|_| mean).collect();
    let (axis, t, r) = errors(&pred, &test.labels);
    let (paxis, pt, pr) = errors(&prior, &test.labels);
    println!("| predictor | translation mm | rotation ° | |Δt| x y z (mm) | |Δr| x y z (°) |");
    println!("| --- | --- | --- | --- | --- |");
    let row = |name: &str, a: &[f64; 6], t: f64, r: f64| {
        println!(
            "| {name} | {t:.2} | {r:.2} | {:.2} {:.2} {:.2} | {:.2} {:.2} {:.2} |",
            a[0], a[1], a[2], a[3], a[4], a[5]
        )
    };
    row("vision probe (points + state)", &axis, t, r);
    row("training mean (no information)", &paxis, pt, pr);
    println!(
        "{}",
        serde_json::json!({
            "robot_state": !no_state,
            "train_frames": train.n,
            "heldout_frames": test.n,
            "steps": steps,
            "probe": {"translation_mm": t, "rotation_deg": r, "per_axis_abs": axis},
            "mean_predictor": {"translation_mm": pt, "rotation_deg": pr, "per_axis_abs": paxis},
        })
    );
    Ok(())
}
