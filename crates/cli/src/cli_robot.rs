//! `poco robot …`: inspect a robot model and run forward and inverse kinematics from the shell.
//!
//! Thin over poco-robot: every number printed comes from [`poco_robot::Robot`] and
//! [`poco_robot::QpIk`]. The default robot is the embedded UR5 with the tactile gripper
//! (`Robot::ur5_with_gripper`); `--urdf FILE` loads another one. Poses are in the robot's root
//! link frame (`base_link` for the UR5), positions in metres, rotations as quaternions
//! (x, y, z, w) and rotation vectors (axis × angle, rad).

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use clap::{Args, Subcommand};
use poco_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use poco_robot::{IkSolver, LinkId, QpIk, Robot, UR5_HOME, UR5_JOINTS};
use serde_json::{Value, json};

/// Robot model tools: links and limits, forward and inverse kinematics.
#[derive(Args, Debug)]
pub struct RobotArgs {
    #[command(subcommand)]
    command: RobotCommand,
}

/// Options shared by every `poco robot` subcommand.
#[derive(Args, Debug)]
struct ModelArgs {
    /// URDF file to load instead of the embedded UR5 with gripper.
    #[arg(long, value_name = "FILE")]
    urdf: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand, Debug)]
enum RobotCommand {
    /// List the links, joints, joint limits and collision shapes.
    Info {
        #[command(flatten)]
        model: ModelArgs,
    },
    /// Forward kinematics: the pose of a link at given joint positions.
    Fk {
        /// Joint positions q1,…,qn (rad or m), in configuration order: all movable joints, or
        /// only the IK joints (for the default robot: the six arm joints, fingers closed).
        #[arg(long, value_name = "Q1,…", allow_hyphen_values = true)]
        joints: String,
        /// The link whose pose to print (default: `tcp`, else `tool0`).
        #[arg(long)]
        link: Option<String>,
        #[command(flatten)]
        model: ModelArgs,
    },
    /// Inverse kinematics: joint positions placing a link at a target pose.
    Ik {
        /// Target pose x,y,z,rx,ry,rz: position (m) and rotation vector (rad) in the base frame.
        #[arg(long, value_name = "X,Y,Z,RX,RY,RZ", allow_hyphen_values = true)]
        target: String,
        /// Seed joint positions, as for `fk --joints` (default: the UR5 home pose, or zeros).
        #[arg(long, value_name = "Q1,…", allow_hyphen_values = true)]
        seed: Option<String>,
        /// The link to place (default: `tcp`, else `tool0`).
        #[arg(long)]
        link: Option<String>,
        #[command(flatten)]
        model: ModelArgs,
    },
}

/// Runs a `poco robot` subcommand.
pub fn run(args: RobotArgs) -> Result<()> {
    match args.command {
        RobotCommand::Info { model } => {
            let robot = load(&model)?;
            print(&model, info_json(&robot), info_text(&robot))
        }
        RobotCommand::Fk {
            joints,
            link,
            model,
        } => {
            let robot = load(&model)?;
            let link = pick_link(&robot, link.as_deref())?;
            let q = configuration(&robot, &parse_list(&joints, "--joints")?, "--joints")?;
            let pose = robot.link_pose(&q, link)?;
            let report = json!({
                "robot": robot.name(),
                "link": robot.link(link)?.name,
                "frame": base_frame(&robot),
                "joint_names": robot.movable_joint_names(),
                "joints": q,
                "pose": pose_json(&pose),
            });
            let text = format!(
                "{} in {} at q = {}\n{}",
                robot.link(link)?.name,
                base_frame(&robot),
                format_list(&q),
                pose_text(&pose)
            );
            print(&model, report, text)
        }
        RobotCommand::Ik {
            target,
            seed,
            link,
            model,
        } => {
            let robot = load(&model)?;
            let link = pick_link(&robot, link.as_deref())?;
            let target = parse_target(&target)?;
            let seed = match seed {
                Some(text) => configuration(&robot, &parse_list(&text, "--seed")?, "--seed")?,
                None => default_seed(&robot),
            };
            let solution = QpIk::default().solve(&robot, link, &target, &seed)?;
            let achieved = robot.link_pose(&solution.q, link)?;
            let report = json!({
                "robot": robot.name(),
                "link": robot.link(link)?.name,
                "frame": base_frame(&robot),
                "joint_names": robot.movable_joint_names(),
                "joints": solution.q,
                "position_error": solution.position_error,
                "rotation_error": solution.rotation_error,
                "iterations": solution.iterations,
                "achieved": pose_json(&achieved),
            });
            let mut text = String::new();
            for (name, value) in robot.movable_joint_names().iter().zip(&solution.q) {
                text.push_str(&format!("{name:<24} {value:>10.6}\n"));
            }
            text.push_str(&format!(
                "position error {:.3e} m, rotation error {:.3e} rad, {} iterations\n{}",
                solution.position_error,
                solution.rotation_error,
                solution.iterations,
                pose_text(&achieved)
            ));
            print(&model, report, text)
        }
    }
}

fn load(model: &ModelArgs) -> Result<Robot> {
    match &model.urdf {
        Some(path) => Ok(Robot::from_urdf_file(path)?),
        None => Ok(Robot::ur5_with_gripper()),
    }
}

fn print(model: &ModelArgs, report: Value, text: String) -> Result<()> {
    if model.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", text.trim_end());
    }
    Ok(())
}

fn base_frame(robot: &Robot) -> &str {
    robot.links()[robot.root().0].name.as_str()
}

fn pick_link(robot: &Robot, name: Option<&str>) -> Result<LinkId> {
    match name {
        Some(name) => Ok(robot.link_id(name)?),
        None => ["tcp", "tool0"]
            .iter()
            .find_map(|n| robot.link_id(n).ok())
            .ok_or_else(|| {
                anyhow!(
                    "robot '{}' has no tcp or tool0 link; pass --link",
                    robot.name()
                )
            }),
    }
}

/// Parses a comma-separated list of numbers, naming the option and the bad entry on error.
fn parse_list(text: &str, option: &str) -> Result<Vec<f64>> {
    text.split(',')
        .enumerate()
        .map(|(i, part)| {
            let part = part.trim();
            let value: f64 = part
                .parse()
                .with_context(|| format!("{option}: entry {} ('{part}') is not a number", i + 1))?;
            if !value.is_finite() {
                bail!("{option}: entry {} ('{part}') is not finite", i + 1);
            }
            Ok(value)
        })
        .collect()
}

/// A full configuration from either all movable joints or only the IK joints (the others, such
/// as gripper fingers, take the zero configuration).
fn configuration(robot: &Robot, values: &[f64], option: &str) -> Result<Vec<f64>> {
    let q = configuration_unchecked(robot, values, option)?;
    // Positions outside a joint's limits describe no pose the robot can take.
    for (&v, j) in q.iter().zip(robot.movable_joints()) {
        let joint = &robot.joints()[j.0];
        if !joint.limits.contains(v) {
            bail!(
                "{option}: joint `{}` = {v} is outside its limits [{}, {}]",
                joint.name,
                joint.limits.lower,
                joint.limits.upper
            );
        }
    }
    Ok(q)
}

fn configuration_unchecked(robot: &Robot, values: &[f64], option: &str) -> Result<Vec<f64>> {
    if values.len() == robot.dof() {
        return Ok(values.to_vec());
    }
    let mut q = robot.zero_configuration();
    let mut active = Vec::new();
    for (i, j) in robot.movable_joints().iter().enumerate() {
        if !robot.is_ik_excluded(*j)? {
            active.push(i);
        }
    }
    if values.len() == active.len() && active.len() < robot.dof() {
        for (&i, &v) in active.iter().zip(values) {
            q[i] = v;
        }
        return Ok(q);
    }
    let names = robot.movable_joint_names().join(", ");
    if active.len() < robot.dof() {
        bail!(
            "{option}: got {} values; give {} (all of {names}) or {} (all but the IK-excluded joints)",
            values.len(),
            robot.dof(),
            active.len()
        );
    }
    bail!(
        "{option}: got {} values; give {} ({names})",
        values.len(),
        robot.dof()
    );
}

fn default_seed(robot: &Robot) -> Vec<f64> {
    let mut q = robot.zero_configuration();
    for (name, value) in UR5_JOINTS.iter().zip(UR5_HOME) {
        if let Ok(j) = robot.joint_id(name)
            && let Ok(i) = robot.dof_index(j)
        {
            q[i] = value;
        }
    }
    q
}

fn parse_target(text: &str) -> Result<Isometry3<f64>> {
    let v = parse_list(text, "--target")?;
    let [x, y, z, rx, ry, rz] = v[..] else {
        bail!(
            "--target: got {} values; give x,y,z,rx,ry,rz (m, rotation vector in rad)",
            v.len()
        );
    };
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_scaled_axis(Vector3::new(rx, ry, rz)),
    ))
}

fn pose_json(pose: &Isometry3<f64>) -> Value {
    let p = pose.translation.vector;
    let q = pose.rotation.coords;
    let r = pose.rotation.scaled_axis();
    json!({
        "position": [p.x, p.y, p.z],
        "quaternion_xyzw": [q.x, q.y, q.z, q.w],
        "rotation_vector": [r.x, r.y, r.z],
    })
}

fn pose_text(pose: &Isometry3<f64>) -> String {
    let p = pose.translation.vector;
    let q = pose.rotation.coords;
    let r = pose.rotation.scaled_axis();
    format!(
        "position (m)            {}\nquaternion (x y z w)    {}\nrotation vector (rad)   {}",
        format_list(&[p.x, p.y, p.z]),
        format_list(&[q.x, q.y, q.z, q.w]),
        format_list(&[r.x, r.y, r.z]),
    )
}

fn format_list(values: &[f64]) -> String {
    values
        .iter()
        .map(|v| format!("{v:.6}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn limit_json(value: f64) -> Value {
    if value.is_finite() {
        json!(value)
    } else {
        Value::Null
    }
}

fn info_json(robot: &Robot) -> Value {
    let links: Vec<Value> = robot
        .links()
        .iter()
        .map(|l| {
            let collisions = match l.unsupported_meshes.first() {
                Some(mesh) => json!({ "unsupported_mesh": mesh }),
                None => json!(l.collisions.len()),
            };
            json!({
                "name": l.name,
                "parent_joint": l.parent_joint.map(|j| robot.joints()[j.0].name.clone()),
                "mass": l.inertial.as_ref().map(|i| i.mass),
                "collisions": collisions,
            })
        })
        .collect();
    let joints: Vec<Value> = robot
        .joints()
        .iter()
        .enumerate()
        .map(|(id, j)| {
            json!({
                "name": j.name,
                "type": j.kind.urdf_name(),
                "parent": robot.links()[j.parent.0].name,
                "child": robot.links()[j.child.0].name,
                "axis": j.kind.axis().map(|a| [a.x, a.y, a.z]),
                "configuration_index": j.dof_index,
                "ik_excluded": robot.is_ik_excluded(poco_robot::JointId(id)).unwrap_or(false),
                "lower": limit_json(j.limits.lower),
                "upper": limit_json(j.limits.upper),
                "velocity": limit_json(j.limits.velocity),
                "effort": limit_json(j.limits.effort),
            })
        })
        .collect();
    json!({
        "robot": robot.name(),
        "base_frame": base_frame(robot),
        "dof": robot.dof(),
        "movable_joints": robot.movable_joint_names(),
        "links": links,
        "joints": joints,
    })
}

fn info_text(robot: &Robot) -> String {
    let mut s = format!(
        "robot '{}': {} links, {} joints, {} degrees of freedom (base frame {})\n\nmovable joints (configuration order):\n",
        robot.name(),
        robot.links().len(),
        robot.joints().len(),
        robot.dof(),
        base_frame(robot)
    );
    let show = |v: f64| {
        if v.is_finite() {
            format!("{v:.4}")
        } else {
            "unlimited".to_string()
        }
    };
    for (i, j) in robot.movable_joints().iter().enumerate() {
        let joint = &robot.joints()[j.0];
        let excluded = if robot.is_ik_excluded(*j).unwrap_or(false) {
            "  (not moved by IK)"
        } else {
            ""
        };
        s.push_str(&format!(
            "  q[{i}] {:<22} {:<10} [{}, {}]  velocity {}  effort {}{excluded}\n",
            joint.name,
            joint.kind.urdf_name(),
            show(joint.limits.lower),
            show(joint.limits.upper),
            show(joint.limits.velocity),
            show(joint.limits.effort),
        ));
    }
    s.push_str("\nlinks (parent joint; mass; collision primitives):\n");
    for l in robot.links() {
        let parent = l
            .parent_joint
            .map(|j| robot.joints()[j.0].name.as_str())
            .unwrap_or("(root)");
        let mass = l
            .inertial
            .as_ref()
            .map(|i| format!("{:.4} kg", i.mass))
            .unwrap_or_else(|| "no mass".to_string());
        let shapes = match l.unsupported_meshes.first() {
            Some(mesh) => format!("mesh '{mesh}' (unsupported)"),
            None => format!("{} primitives", l.collisions.len()),
        };
        s.push_str(&format!(
            "  {:<20} {parent:<32} {mass:<12} {shapes}\n",
            l.name
        ));
    }
    s
}
