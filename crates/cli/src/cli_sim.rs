//! `poco render`: one picture of a simulated episode at a chosen control step — the front and
//! wrist RGB views, the point cloud projected into the front camera (coloured by height), both
//! tactile images with their marker displacements drawn as arrows, and the robot and task state
//! as text.
//!
//! Thin over poco-sim: the episode is `SimEnv` at the paper's sensor resolution
//! ([`EnvConfig::paper`]: 84 × 84 RGB and tactile, 512 points) driven by the scripted expert for
//! `--step` control steps; sensor sizes do not change the physics, so the picture shows the same
//! episode `poco collect` records for that seed. The PNG is written to a temporary file beside
//! `--out` and renamed, so an interrupted run leaves no half-written picture.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use plotters::prelude::*;
use poco_data::{Observation, RgbImage};
use poco_sim::camera::CameraConfig;
use poco_sim::math::{pose_from_vector, rotation_angle, rotation_from_6d};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv, StepInfo};
use poco_tactile::TactileReading;

/// Render one frame of a simulated episode to a PNG.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Task name (`plug-insert`, `wrench-hang`, `nut-square`).
    #[arg(long)]
    task: String,
    /// Episode seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Control steps the scripted expert takes before the picture (0: right after reset). An
    /// episode that ends earlier is drawn at its last step.
    #[arg(long, default_value_t = 0)]
    step: usize,
    /// What the expert knows of the in-hand pose: `measured` (the demonstrator) or `nominal`
    /// (ignores the grasp offset).
    #[arg(long, default_value = "measured")]
    expert: String,
    /// Output PNG file.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

/// Width and height of the picture, pixels.
pub const FRAME_SIZE: (u32, u32) = (1104, 830);
/// Side of one image panel, pixels.
const PANEL: i32 = 336;
const MARGIN: i32 = 24;
/// Marker displacements are drawn this many times longer than they are.
const ARROW_GAIN: f32 = 5.0;

/// Runs `poco render`.
pub fn run(args: RenderArgs) -> Result<()> {
    let knowledge = match args.expert.as_str() {
        "measured" => InHandKnowledge::Measured,
        "nominal" => InHandKnowledge::Nominal,
        other => bail!("unknown --expert `{other}`; use `measured` or `nominal`"),
    };
    if args.out.extension().and_then(|e| e.to_str()) != Some("png") {
        bail!("--out {} must end in .png", args.out.display());
    }
    // Checked before any simulation (the drawing library's own message is an I/O debug dump).
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.is_dir()
    {
        bail!(
            "--out {}: the directory {} does not exist",
            args.out.display(),
            dir.display()
        );
    }
    let config = EnvConfig {
        max_steps: None,
        ..EnvConfig::paper()
    };
    let mut env = SimEnv::new(&args.task, config)?;
    let mut obs = env
        .reset(args.seed)
        .with_context(|| format!("resetting {} with seed {}", args.task, args.seed))?;
    let plan = env
        .layout()
        .ok_or_else(|| anyhow!("no layout after reset"))?
        .plan
        .clone();
    let mut expert = ScriptedExpert::new(plan, knowledge);
    let mut last_info: Option<StepInfo> = None;
    for k in 0..args.step {
        let action = expert.act(&obs);
        let (next, info) = env
            .step(&action)
            .with_context(|| format!("control step {}", k + 1))?;
        obs = next;
        let done = info.done;
        last_info = Some(info);
        if done {
            break;
        }
    }
    let text = state_text(&env, &obs, last_info.as_ref(), &args, expert.phase_name());
    let temporary = temporary_path(&args.out);
    draw(&temporary, &env, &obs, &text)
        .with_context(|| format!("drawing {}", args.out.display()))?;
    std::fs::rename(&temporary, &args.out).with_context(|| {
        let _ = std::fs::remove_file(&temporary);
        format!("moving the picture to {}", args.out.display())
    })?;
    println!(
        "wrote {} ({}×{} px): {} seed {} at step {}",
        args.out.display(),
        FRAME_SIZE.0,
        FRAME_SIZE.1,
        args.task,
        args.seed,
        last_info.as_ref().map_or(0, |i| i.step)
    );
    Ok(())
}

fn temporary_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("frame")
        .to_string();
    out.with_file_name(format!(".{stem}.tmp-{}.png", std::process::id()))
}

/// The lines of the state panel.
fn state_text(
    env: &SimEnv,
    obs: &Observation,
    info: Option<&StepInfo>,
    args: &RenderArgs,
    phase: &str,
) -> Vec<String> {
    let s = &obs.state;
    let mut lines = vec![
        format!(
            "{}  seed {}  step {}",
            args.task,
            args.seed,
            info.map_or(0, |i| i.step)
        ),
        format!(
            "t = {:.1} s   expert: {} ({})",
            obs.time_s, args.expert, phase
        ),
        format!(
            "TCP  {:+.3} {:+.3} {:+.3} m",
            s.ee_position[0], s.ee_position[1], s.ee_position[2]
        ),
    ];
    if let Some(r) = rotation_from_6d(&s.ee_rotation_6d) {
        let down = r * poco_sim::math::Vec3::Z;
        lines.push(format!(
            "approach axis {:+.2} {:+.2} {:+.2}",
            down.x, down.y, down.z
        ));
    }
    lines.push(format!("gripper opening {:.1} mm", s.gripper_opening * 1e3));
    let p = &obs.privileged;
    lines.push(format!(
        "pad contact  left {}  right {}",
        yes_no(p.finger_contact[0]),
        yes_no(p.finger_contact[1])
    ));
    if p.finger_contact.iter().all(|c| *c) {
        let pose = pose_from_vector(&p.in_hand_pose);
        let t = pose.translation * 1e3;
        lines.push(format!(
            "in-hand pose vs nominal  {:+.1} {:+.1} {:+.1} mm, {:.1}°",
            t.x,
            t.y,
            t.z,
            rotation_angle(pose.rotation).to_degrees()
        ));
    } else {
        lines.push("in-hand pose  (not grasped)".into());
    }
    if let Some(layout) = env.layout() {
        let o = layout.offset;
        lines.push(format!(
            "grasp offset  along {:+.1} mm, depth {:+.1} mm, tilt {:+.1}°",
            o.along * 1e3,
            o.depth * 1e3,
            o.tilt.to_degrees()
        ));
    }
    if let Some(i) = info {
        let f = i.external_force;
        lines.push(format!(
            "external force {:.1} N",
            (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()
        ));
        lines.push(format!(
            "arm: tracking {:.2} mm{}{}",
            i.arm.position_error * 1e3,
            if i.arm.limited { ", limited" } else { "" },
            if i.arm.contact {
                ", touching a part"
            } else {
                ""
            }
        ));
        lines.push(format!(
            "success {}   done {}",
            yes_no(i.success),
            yes_no(i.done)
        ));
    }
    if let Some(arm) = env.arm() {
        let q: Vec<String> = arm.joints()[..6]
            .iter()
            .map(|v| format!("{:+.2}", v))
            .collect();
        lines.push(format!("joints {} rad", q.join(" ")));
    }
    lines
}

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

fn draw(path: &Path, env: &SimEnv, obs: &Observation, text: &[String]) -> Result<()> {
    poco_eval::plot::register_font()?;
    let root = BitMapBackend::new(path, FRAME_SIZE).into_drawing_area();
    let fail = |e: &dyn std::fmt::Display| anyhow!("{e}");
    root.fill(&RGBColor(246, 246, 244)).map_err(|e| fail(&e))?;
    let col = |i: i32| MARGIN + i * (PANEL + MARGIN);
    let row = |i: i32| 2 * MARGIN + i * (PANEL + 2 * MARGIN);
    let label = |area: &Area<'_>, s: &str, x: i32, y: i32| -> Result<()> {
        let font = ("sans-serif", 17).into_font().color(&BLACK);
        area.draw(&Text::new(s.to_string(), (x, y - 20), font))
            .map_err(|e| anyhow!("{e}"))
    };
    // Row 1: the two RGB views and the projected point cloud.
    if let Some(img) = &obs.rgb_front {
        draw_rgb(&root, img, col(0), row(0))?;
    }
    label(&root, "front RGB", col(0), row(0))?;
    if let Some(img) = &obs.rgb_wrist {
        draw_rgb(&root, img, col(1), row(0))?;
    }
    label(&root, "wrist RGB", col(1), row(0))?;
    draw_cloud(&root, env, obs, col(2), row(0))?;
    label(
        &root,
        &format!(
            "point cloud ({} pts, front, colour = height)",
            obs.point_cloud.len()
        ),
        col(2),
        row(0),
    )?;
    // Row 2: the tactile images with marker arrows, and the state.
    let gel = &env.config().tactile;
    let gel_mm = [gel.gel_width_mm, gel.gel_height_mm];
    draw_tactile(&root, &obs.tactile.left, gel_mm, col(0), row(1))?;
    label(
        &root,
        &format!("left tactile (markers ×{ARROW_GAIN})"),
        col(0),
        row(1),
    )?;
    draw_tactile(&root, &obs.tactile.right, gel_mm, col(1), row(1))?;
    label(
        &root,
        &format!("right tactile (markers ×{ARROW_GAIN})"),
        col(1),
        row(1),
    )?;
    label(&root, "state", col(2), row(1))?;
    let body = ("sans-serif", 14).into_font().color(&BLACK);
    for (i, line) in text.iter().enumerate() {
        root.draw(&Text::new(
            line.clone(),
            (col(2), row(1) + 4 + 21 * i as i32),
            body.clone(),
        ))
        .map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Draws an image given per pixel by `pixel(i, j)` (row, column) scaled into one panel.
fn draw_pixels(
    area: &Area<'_>,
    width: usize,
    height: usize,
    x0: i32,
    y0: i32,
    pixel: impl Fn(usize, usize) -> RGBColor,
) -> Result<()> {
    let scale = PANEL as f32 / width.max(height) as f32;
    for i in 0..height {
        for j in 0..width {
            let xa = x0 + (j as f32 * scale).round() as i32;
            let ya = y0 + (i as f32 * scale).round() as i32;
            let xb = x0 + ((j + 1) as f32 * scale).round() as i32;
            let yb = y0 + ((i + 1) as f32 * scale).round() as i32;
            area.draw(&Rectangle::new([(xa, ya), (xb, yb)], pixel(i, j).filled()))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    Ok(())
}

fn draw_rgb(area: &Area<'_>, img: &RgbImage, x0: i32, y0: i32) -> Result<()> {
    if img.data.len() != img.width * img.height * 3 {
        bail!(
            "RGB image of {}×{} has {} bytes",
            img.width,
            img.height,
            img.data.len()
        );
    }
    draw_pixels(area, img.width, img.height, x0, y0, |i, j| {
        let k = (i * img.width + j) * 3;
        RGBColor(img.data[k], img.data[k + 1], img.data[k + 2])
    })
}

fn draw_tactile(
    area: &Area<'_>,
    reading: &TactileReading,
    gel_mm: [f32; 2],
    x0: i32,
    y0: i32,
) -> Result<()> {
    let img = &reading.image;
    let plane = img.width * img.height;
    if img.data.len() != 3 * plane {
        bail!(
            "tactile image of {}×{} has {} values",
            img.width,
            img.height,
            img.data.len()
        );
    }
    let byte = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    draw_pixels(area, img.width, img.height, x0, y0, |i, j| {
        let k = i * img.width + j;
        RGBColor(
            byte(img.data[k]),
            byte(img.data[plane + k]),
            byte(img.data[2 * plane + k]),
        )
    })?;
    // Marker arrows: gel millimetres → panel pixels (the gel fills the panel).
    let scale = PANEL as f32 / gel_mm[0].max(gel_mm[1]);
    let to_px = |p: [f32; 2]| {
        (
            x0 + (p[0] * scale).round() as i32,
            y0 + (p[1] * scale).round() as i32,
        )
    };
    let arrow = RGBColor(220, 30, 30).stroke_width(2);
    for (r, c) in reading
        .markers
        .reference
        .iter()
        .zip(&reading.markers.current)
    {
        let d = [c[0] - r[0], c[1] - r[1]];
        let tip = [r[0] + ARROW_GAIN * d[0], r[1] + ARROW_GAIN * d[1]];
        let (a, b) = (to_px(*r), to_px(tip));
        area.draw(&Circle::new(a, 2, RGBColor(20, 20, 20).filled()))
            .map_err(|e| anyhow!("{e}"))?;
        let len = ((b.0 - a.0).pow(2) + (b.1 - a.1).pow(2)) as f32;
        if len < 4.0 {
            continue;
        }
        area.draw(&PathElement::new(vec![a, b], arrow))
            .map_err(|e| anyhow!("{e}"))?;
        // Arrowhead: two short strokes back from the tip at ±25°.
        let (dx, dy) = ((b.0 - a.0) as f32, (b.1 - a.1) as f32);
        let n = len.sqrt();
        for side in [-1.0f32, 1.0] {
            let (s, c) = (side * 25f32.to_radians()).sin_cos();
            let hx = -(dx * c - dy * s) / n * 6.0;
            let hy = -(dx * s + dy * c) / n * 6.0;
            let head = (b.0 + hx.round() as i32, b.1 + hy.round() as i32);
            area.draw(&PathElement::new(vec![b, head], arrow))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    Ok(())
}

fn draw_cloud(area: &Area<'_>, env: &SimEnv, obs: &Observation, x0: i32, y0: i32) -> Result<()> {
    area.draw(&Rectangle::new(
        [(x0, y0), (x0 + PANEL, y0 + PANEL)],
        RGBColor(28, 30, 36).filled(),
    ))
    .map_err(|e| anyhow!("{e}"))?;
    let cam = CameraConfig::front(PANEL as usize, PANEL as usize);
    let k = cam.intrinsics()?;
    let to_cam = cam.local_pose().inverse();
    let ws = env.workspace();
    let (z_lo, z_hi) = (ws.min[2], ws.max[2].min(0.12));
    let mut pts: Vec<(f32, i32, i32, RGBColor)> = obs
        .point_cloud
        .points
        .iter()
        .filter_map(|p| {
            let c = to_cam * poco_sim::math::Vec3::from(*p);
            if c.z <= 1e-3 {
                return None;
            }
            let u = k.fx * (c.x / c.z) as f64 + k.cx;
            let v = k.fy * (c.y / c.z) as f64 + k.cy;
            let t = ((p[2] - z_lo) / (z_hi - z_lo)).clamp(0.0, 1.0);
            Some((
                c.z,
                x0 + u.round() as i32,
                y0 + v.round() as i32,
                height_color(t),
            ))
        })
        .filter(|(_, u, v, _)| *u >= x0 && *u < x0 + PANEL && *v >= y0 && *v < y0 + PANEL)
        .collect();
    // Far points first, so near ones cover them.
    pts.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (_, u, v, color) in pts {
        area.draw(&Circle::new((u, v), 3, color.filled()))
            .map_err(|e| anyhow!("{e}"))?;
    }
    Ok(())
}

/// A blue → green → yellow ramp for `t ∈ [0, 1]`.
fn height_color(t: f32) -> RGBColor {
    let stops = [
        (40.0, 70.0, 200.0),
        (40.0, 190.0, 120.0),
        (250.0, 220.0, 40.0),
    ];
    let s = t * 2.0;
    let (a, b, f) = if s < 1.0 {
        (stops[0], stops[1], s)
    } else {
        (stops[1], stops[2], s - 1.0)
    };
    let mix = |x: f32, y: f32| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}
