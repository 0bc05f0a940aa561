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
//!
//! With `--episode` the whole episode becomes an animated GIF, one frame per control step
//! (`--every N`: every N-th): driven by the scripted expert, or with `--run DIR` by that run's
//! policy exactly as `poco eval` runs the seed (its sensor settings, its noise stream, the
//! receding horizon), with the chunk the policy last predicted drawn over the point cloud
//! (magenta; the executed part filled).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use plotters::prelude::*;
use poco_data::{Observation, RgbImage};
use poco_sim::camera::CameraConfig;
use poco_sim::math::{pose_from_vector, rotation_angle, rotation_from_6d};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv, StepInfo};
use poco_tactile::TactileReading;

/// Render one frame of a simulated episode to a PNG, or a whole episode to a GIF.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Task name (`plug-insert`, `wrench-hang`, `nut-square`, `threading`,
    /// `toothbrush-insert`; with `--run`, default: the run's task).
    #[arg(long)]
    task: Option<String>,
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
    /// Output file: a PNG, or with `--episode` a GIF.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Render the whole episode as an animated GIF instead of one step.
    #[arg(long)]
    episode: bool,
    /// With `--episode`: the run (or shipped model) whose policy acts instead of the expert,
    /// as `poco eval` runs this seed.
    #[arg(long, value_name = "DIR", requires = "episode")]
    run: Option<PathBuf>,
    /// With `--episode`: draw every N-th control step (the first and last always).
    #[arg(long, default_value_t = 1, value_parser = crate::at_least_one, requires = "episode")]
    every: usize,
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
    let ext = if args.episode { "gif" } else { "png" };
    if args.out.extension().and_then(|e| e.to_str()) != Some(ext) {
        bail!(
            "--out {} must end in .{ext}{}",
            args.out.display(),
            if args.episode { " with --episode" } else { "" }
        );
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
    if args.episode {
        return run_episode_gif(&args, knowledge);
    }
    let task = args
        .task
        .clone()
        .ok_or_else(|| anyhow!("--task is required ({})", poco_sim::TASK_NAMES.join(", ")))?;
    let config = EnvConfig {
        max_steps: None,
        ..EnvConfig::paper()
    };
    let mut env = SimEnv::new(&task, config)?;
    let mut obs = env
        .reset(args.seed)
        .with_context(|| format!("resetting {task} with seed {}", args.seed))?;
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
    let agent = format!("expert: {} ({})", args.expert, expert.phase_name());
    let text = state_text(&env, &obs, last_info.as_ref(), &task, args.seed, &agent);
    let temporary = temporary_path(&args.out);
    let drawn = (|| {
        let root = BitMapBackend::new(&temporary, FRAME_SIZE).into_drawing_area();
        draw(&root, &env, &obs, &text, None)?;
        root.present().map_err(|e| anyhow!("{e}"))
    })();
    drawn.with_context(|| format!("drawing {}", args.out.display()))?;
    std::fs::rename(&temporary, &args.out).with_context(|| {
        let _ = std::fs::remove_file(&temporary);
        format!("moving the picture to {}", args.out.display())
    })?;
    println!(
        "wrote {} ({}×{} px): {task} seed {} at step {}",
        args.out.display(),
        FRAME_SIZE.0,
        FRAME_SIZE.1,
        args.seed,
        last_info.as_ref().map_or(0, |i| i.step)
    );
    Ok(())
}

/// Frame delay of the GIF: the control period (10 Hz), in GIF's 10 ms units via plotters' ms.
const FRAME_DELAY_MS: u32 = 100;

/// `poco render --episode`: the whole episode as a GIF (see the module docs).
fn run_episode_gif(args: &RenderArgs, knowledge: InHandKnowledge) -> Result<()> {
    use poco_eval::rollout::{Agent, ExpertAgent, PolicyAgent, run_episode_observed};
    let (mut agent, mut config, task, who): (Box<dyn Agent>, EnvConfig, String, String) =
        match &args.run {
            Some(run) => {
                let policy = poco_eval::Policy::load(run)
                    .with_context(|| format!("loading the policy of {}", run.display()))?;
                let task = args.task.clone().unwrap_or(policy.config().task.clone());
                let config = policy.env_config();
                let who = format!("policy: {}", policy.config().name);
                (Box::new(PolicyAgent::new(policy, None)), config, task, who)
            }
            None => {
                let task = args.task.clone().ok_or_else(|| {
                    anyhow!(
                        "--task is required without --run ({})",
                        poco_sim::TASK_NAMES.join(", ")
                    )
                })?;
                let config = EnvConfig {
                    max_steps: None,
                    ..EnvConfig::paper()
                };
                (
                    Box::new(ExpertAgent::new(knowledge)),
                    config,
                    task,
                    format!("expert: {}", args.expert),
                )
            }
        };
    // The RGB views are drawn even where the policy reads none; cameras change no physics, so
    // the episode stays the one `poco eval` runs.
    let paper = EnvConfig::paper();
    config.rgb_front = config.rgb_front.or(paper.rgb_front);
    config.rgb_wrist = config.rgb_wrist.or(paper.rgb_wrist);
    let mut env = SimEnv::new(&task, config)?;
    let temporary = temporary_path(&args.out);
    let root = BitMapBackend::gif(&temporary, FRAME_SIZE, FRAME_DELAY_MS)
        .map_err(|e| anyhow!("{}: {e}", args.out.display()))?
        .into_drawing_area();
    let mut frames = 0usize;
    let mut chunk: Option<Vec<poco_data::Action>> = None;
    // The step after which the current chunk's first action was executed.
    let mut executed_from = 0usize;
    let to = agent.obs_steps();
    let outcome = run_episode_observed(&mut env, agent.as_mut(), args.seed, &mut |view| {
        let step = view.info.map_or(0, |i| i.step);
        if let Some(plan) = view.plan
            && let Some(c) = &plan.chunk
            && chunk.as_ref() != Some(c)
        {
            chunk = Some(c.clone());
            executed_from = step;
        }
        let done = view.info.is_some_and(|i| i.done);
        if step.is_multiple_of(args.every) || done {
            let text = state_text(
                view.env,
                view.observation,
                view.info,
                &task,
                args.seed,
                &who,
            );
            // Filled: the chunk's actions up to the one just executed (index To − 1 onwards).
            let overlay = chunk.as_deref().map(|c| (c, to + step - executed_from));
            let frame = || -> Result<()> {
                draw(&root, view.env, view.observation, &text, overlay)?;
                root.present().map_err(|e| anyhow!("{e}"))
            };
            frame().map_err(|e| poco_eval::EvalError::Input {
                what: "frame",
                message: e.to_string(),
            })?;
            frames += 1;
        }
        Ok(())
    });
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            drop(root);
            let _ = std::fs::remove_file(&temporary);
            return Err(e).with_context(|| format!("rendering {} seed {}", task, args.seed));
        }
    };
    drop(root);
    std::fs::rename(&temporary, &args.out).with_context(|| {
        let _ = std::fs::remove_file(&temporary);
        format!("moving the animation to {}", args.out.display())
    })?;
    println!(
        "wrote {} ({} frames of {}×{} px): {task} seed {}, {} — {} after {} steps{}",
        args.out.display(),
        frames,
        FRAME_SIZE.0,
        FRAME_SIZE.1,
        args.seed,
        who,
        if outcome.success {
            "success"
        } else {
            "failure"
        },
        outcome.steps,
        outcome
            .fault
            .as_ref()
            .map_or(String::new(), |f| format!(" ({f})"))
    );
    Ok(())
}

fn temporary_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("frame")
        .to_string();
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("png");
    out.with_file_name(format!(".{stem}.tmp-{}.{ext}", std::process::id()))
}

/// The lines of the state panel.
fn state_text(
    env: &SimEnv,
    obs: &Observation,
    info: Option<&StepInfo>,
    task: &str,
    seed: u64,
    agent: &str,
) -> Vec<String> {
    let s = &obs.state;
    let mut lines = vec![
        format!("{task}  seed {seed}  step {}", info.map_or(0, |i| i.step)),
        format!("t = {:.1} s   {agent}", obs.time_s),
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

/// Draws one frame on `root` (not presented). `chunk`: a predicted chunk and how many of its
/// first actions to draw filled (those already past), over the point cloud.
fn draw(
    root: &Area<'_>,
    env: &SimEnv,
    obs: &Observation,
    text: &[String],
    chunk: Option<(&[poco_data::Action], usize)>,
) -> Result<()> {
    poco_eval::plot::register_font()?;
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
        draw_rgb(root, img, col(0), row(0))?;
    }
    label(root, "front RGB", col(0), row(0))?;
    if let Some(img) = &obs.rgb_wrist {
        draw_rgb(root, img, col(1), row(0))?;
    }
    label(root, "wrist RGB", col(1), row(0))?;
    draw_cloud(root, env, obs, col(2), row(0), chunk)?;
    label(
        root,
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
    draw_tactile(root, &obs.tactile.left, gel_mm, col(0), row(1))?;
    label(
        root,
        &format!("left tactile (markers ×{ARROW_GAIN})"),
        col(0),
        row(1),
    )?;
    draw_tactile(root, &obs.tactile.right, gel_mm, col(1), row(1))?;
    label(
        root,
        &format!("right tactile (markers ×{ARROW_GAIN})"),
        col(1),
        row(1),
    )?;
    label(root, "state", col(2), row(1))?;
    let body = ("sans-serif", 14).into_font().color(&BLACK);
    for (i, line) in text.iter().enumerate() {
        root.draw(&Text::new(
            line.clone(),
            (col(2), row(1) + 4 + 21 * i as i32),
            body.clone(),
        ))
        .map_err(|e| fail(&e))?;
    }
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

fn draw_cloud(
    area: &Area<'_>,
    env: &SimEnv,
    obs: &Observation,
    x0: i32,
    y0: i32,
    chunk: Option<(&[poco_data::Action], usize)>,
) -> Result<()> {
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
    // The predicted chunk's TCP targets, joined in order; those up to the one just executed
    // filled.
    if let Some((actions, executed)) = chunk {
        let project = |p: [f32; 3]| {
            let c = to_cam * poco_sim::math::Vec3::from(p);
            (c.z > 1e-3).then(|| {
                (
                    x0 + (k.fx * (c.x / c.z) as f64 + k.cx).round() as i32,
                    y0 + (k.fy * (c.y / c.z) as f64 + k.cy).round() as i32,
                )
            })
        };
        let inside = |&(u, v): &(i32, i32)| u >= x0 && u < x0 + PANEL && v >= y0 && v < y0 + PANEL;
        let path: Vec<(i32, i32)> = actions
            .iter()
            .filter_map(|a| project(a.ee_position))
            .filter(inside)
            .collect();
        let magenta = RGBColor(230, 40, 200);
        area.draw(&PathElement::new(path.clone(), magenta.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?;
        for (i, &p) in path.iter().enumerate() {
            let style = if i < executed {
                magenta.filled()
            } else {
                magenta.stroke_width(1)
            };
            area.draw(&Circle::new(p, 4, style))
                .map_err(|e| anyhow!("{e}"))?;
        }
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
