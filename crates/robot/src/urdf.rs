//! Loading a URDF document (parsed by urdf-rs) into a validated [`Robot`].
//!
//! What is read:
//! - links with their `<inertial>` (mass, centre-of-mass origin, inertia) and `<collision>`
//!   primitives (`box`, `cylinder`, `capsule`, `sphere`); `<visual>` elements are ignored;
//! - joints of type `revolute`, `continuous`, `prismatic` and `fixed` with `<origin xyz rpy>`
//!   (rpy is the URDF convention, R = Rz(yaw)·Ry(pitch)·Rx(roll)), `<axis xyz>` (default `1 0 0`,
//!   normalised) and `<limit lower upper effort velocity>`.
//!
//! What is rejected, with an error naming the element: malformed XML or numbers, non-finite
//! values, negative masses or sizes, zero axes, revolute/prismatic joints whose limits are not
//! `lower < upper` (a missing `<limit>` reads as `[0, 0]`), `floating` and `planar` joints,
//! duplicate names, joints naming undefined links, links with two parents, several roots, and
//! cycles. Mesh collision shapes are kept by file name and reported when the link's collisions
//! are asked for ([`Robot::collisions`]). `<mimic>` is ignored: a mimic joint becomes an
//! independent degree of freedom.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::error::RobotError;
use crate::model::{
    Collision, Geometry, Inertial, Joint, JointId, JointKind, JointLimits, Link, LinkId,
};
use crate::reach::reach_bounds;
use crate::robot::Robot;

/// Parses URDF text; `origin` names the file in error messages.
pub(crate) fn parse(text: &str, origin: Option<&Path>) -> Result<Robot, RobotError> {
    let parsed = urdf_rs::read_from_string(text).map_err(|e| RobotError::Urdf {
        origin: origin.map(Path::to_path_buf),
        message: e.to_string(),
    })?;
    build(&parsed)
}

fn check_finite(place: &str, field: &'static str, values: &[f64]) -> Result<(), RobotError> {
    for &value in values {
        if !value.is_finite() {
            return Err(RobotError::BadNumber {
                place: place.to_string(),
                field,
                value,
                reason: "not a finite number",
            });
        }
    }
    Ok(())
}

fn check_positive(place: &str, field: &'static str, values: &[f64]) -> Result<(), RobotError> {
    check_finite(place, field, values)?;
    for &value in values {
        if value <= 0.0 {
            return Err(RobotError::BadNumber {
                place: place.to_string(),
                field,
                value,
                reason: "must be positive",
            });
        }
    }
    Ok(())
}

/// `<origin xyz rpy>` as an isometry, R = Rz(yaw)·Ry(pitch)·Rx(roll).
fn pose(place: &str, p: &urdf_rs::Pose) -> Result<Isometry3<f64>, RobotError> {
    check_finite(place, "origin xyz", &p.xyz.0)?;
    check_finite(place, "origin rpy", &p.rpy.0)?;
    let [x, y, z] = p.xyz.0;
    let [roll, pitch, yaw] = p.rpy.0;
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    ))
}

/// A URDF velocity or effort limit: 0 (also what an absent `<limit>` reads as) means "not given".
fn rate_limit(place: &str, field: &'static str, value: f64) -> Result<f64, RobotError> {
    if value.is_nan() || value < 0.0 {
        return Err(RobotError::BadNumber {
            place: place.to_string(),
            field,
            value,
            reason: "must be a non-negative number",
        });
    }
    Ok(if value == 0.0 { f64::INFINITY } else { value })
}

fn joint_kind_and_limits(j: &urdf_rs::Joint) -> Result<(JointKind, JointLimits), RobotError> {
    let place = format!("joint '{}'", j.name);
    let axis = || -> Result<Unit<Vector3<f64>>, RobotError> {
        check_finite(&place, "axis xyz", &j.axis.xyz.0)?;
        let v = Vector3::from(j.axis.xyz.0);
        Unit::try_new(v, 1e-12).ok_or_else(|| RobotError::ZeroAxis(j.name.clone()))
    };
    let velocity = rate_limit(&place, "limit velocity", j.limit.velocity)?;
    let effort = rate_limit(&place, "limit effort", j.limit.effort)?;
    let bounded = |kind: JointKind| -> Result<(JointKind, JointLimits), RobotError> {
        let (lower, upper) = (j.limit.lower, j.limit.upper);
        if lower.is_nan() || upper.is_nan() || lower == f64::INFINITY || upper == f64::NEG_INFINITY
        {
            return Err(RobotError::BadNumber {
                place: place.clone(),
                field: "limit lower/upper",
                value: if lower.is_nan() || lower == f64::INFINITY {
                    lower
                } else {
                    upper
                },
                reason: "not a valid position limit",
            });
        }
        if lower >= upper {
            return Err(RobotError::BadLimits {
                joint: j.name.clone(),
                lower,
                upper,
            });
        }
        Ok((
            kind,
            JointLimits {
                lower,
                upper,
                velocity,
                effort,
            },
        ))
    };
    match j.joint_type {
        urdf_rs::JointType::Fixed => Ok((JointKind::Fixed, JointLimits::UNLIMITED)),
        urdf_rs::JointType::Revolute => bounded(JointKind::Revolute { axis: axis()? }),
        urdf_rs::JointType::Prismatic => bounded(JointKind::Prismatic { axis: axis()? }),
        urdf_rs::JointType::Continuous => Ok((
            JointKind::Continuous { axis: axis()? },
            JointLimits {
                lower: f64::NEG_INFINITY,
                upper: f64::INFINITY,
                velocity,
                effort,
            },
        )),
        ref other => Err(RobotError::UnsupportedJoint {
            joint: j.name.clone(),
            kind: format!("{other:?}").to_lowercase(),
        }),
    }
}

fn inertial(link: &urdf_rs::Link) -> Result<Option<Inertial>, RobotError> {
    let place = format!("link '{}' inertial", link.name);
    let i = &link.inertial;
    check_finite(&place, "mass", &[i.mass.value])?;
    if i.mass.value < 0.0 {
        return Err(RobotError::BadNumber {
            place,
            field: "mass",
            value: i.mass.value,
            reason: "must not be negative",
        });
    }
    let t = &i.inertia;
    check_finite(
        &place,
        "inertia",
        &[t.ixx, t.ixy, t.ixz, t.iyy, t.iyz, t.izz],
    )?;
    if i.mass.value == 0.0 {
        return Ok(None);
    }
    Ok(Some(Inertial {
        mass: i.mass.value,
        origin: pose(&place, &i.origin)?,
        inertia: Matrix3::new(
            t.ixx, t.ixy, t.ixz, //
            t.ixy, t.iyy, t.iyz, //
            t.ixz, t.iyz, t.izz,
        ),
    }))
}

fn collisions(link: &urdf_rs::Link) -> Result<(Vec<Collision>, Vec<String>), RobotError> {
    let mut shapes = Vec::new();
    let mut meshes = Vec::new();
    for (k, c) in link.collision.iter().enumerate() {
        let place = format!("link '{}' collision {k}", link.name);
        let origin = pose(&place, &c.origin)?;
        let geometry = match &c.geometry {
            urdf_rs::Geometry::Box { size } => {
                check_positive(&place, "box size", &size.0)?;
                Geometry::Box {
                    size: Vector3::from(size.0),
                }
            }
            urdf_rs::Geometry::Cylinder { radius, length } => {
                check_positive(&place, "cylinder radius/length", &[*radius, *length])?;
                Geometry::Cylinder {
                    radius: *radius,
                    length: *length,
                }
            }
            urdf_rs::Geometry::Capsule { radius, length } => {
                check_positive(&place, "capsule radius", &[*radius])?;
                check_finite(&place, "capsule length", &[*length])?;
                Geometry::Capsule {
                    radius: *radius,
                    length: length.max(0.0),
                }
            }
            urdf_rs::Geometry::Sphere { radius } => {
                check_positive(&place, "sphere radius", &[*radius])?;
                Geometry::Sphere { radius: *radius }
            }
            urdf_rs::Geometry::Mesh { filename, .. } => {
                meshes.push(filename.clone());
                continue;
            }
        };
        shapes.push(Collision {
            name: c.name.clone(),
            origin,
            geometry,
        });
    }
    Ok((shapes, meshes))
}

/// Follows parent joints from `start` until a link repeats, returning the cycle's link names.
fn find_cycle(start: usize, parent_of: &[Option<usize>], links: &[urdf_rs::Link]) -> Vec<String> {
    let mut seen = vec![false; links.len()];
    let mut path = Vec::new();
    let mut current = start;
    while !seen[current] {
        seen[current] = true;
        path.push(current);
        match parent_of[current] {
            Some(p) => current = p,
            None => break,
        }
    }
    let first = path.iter().position(|&l| l == current).unwrap_or(0);
    let mut cycle: Vec<String> = path[first..]
        .iter()
        .rev()
        .map(|&l| links[l].name.clone())
        .collect();
    if let Some(head) = cycle.first().cloned() {
        cycle.push(head);
    }
    cycle
}

/// Builds a [`Robot`] from a parsed URDF.
pub(crate) fn build(src: &urdf_rs::Robot) -> Result<Robot, RobotError> {
    if src.links.is_empty() {
        return Err(RobotError::NoLinks);
    }
    let mut link_index: HashMap<&str, usize> = HashMap::new();
    for (i, l) in src.links.iter().enumerate() {
        if link_index.insert(l.name.as_str(), i).is_some() {
            return Err(RobotError::DuplicateLink(l.name.clone()));
        }
    }
    let mut joint_names: HashMap<&str, usize> = HashMap::new();
    // For each source link: the source joint whose child it is, and the parent link.
    let mut parent_joint: Vec<Option<usize>> = vec![None; src.links.len()];
    let mut parent_of: Vec<Option<usize>> = vec![None; src.links.len()];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); src.links.len()];
    for (ji, j) in src.joints.iter().enumerate() {
        if joint_names.insert(j.name.as_str(), ji).is_some() {
            return Err(RobotError::DuplicateJoint(j.name.clone()));
        }
        let find = |name: &str, role: &'static str| {
            link_index
                .get(name)
                .copied()
                .ok_or_else(|| RobotError::MissingLink {
                    joint: j.name.clone(),
                    role,
                    link: name.to_string(),
                })
        };
        let parent = find(&j.parent.link, "parent")?;
        let child = find(&j.child.link, "child")?;
        if let Some(previous) = parent_joint[child] {
            return Err(RobotError::TwoParents {
                link: j.child.link.clone(),
                first: src.joints[previous].name.clone(),
                second: j.name.clone(),
            });
        }
        parent_joint[child] = Some(ji);
        parent_of[child] = Some(parent);
        children[parent].push(ji);
    }
    let roots: Vec<usize> = (0..src.links.len())
        .filter(|&l| parent_joint[l].is_none())
        .collect();
    let root = match roots.as_slice() {
        [] => return Err(RobotError::Cycle(find_cycle(0, &parent_of, &src.links))),
        [r] => *r,
        many => {
            return Err(RobotError::MultipleRoots(
                many.iter().map(|&l| src.links[l].name.clone()).collect(),
            ));
        }
    };

    // Depth-first from the root; children in the order of their joints in the file.
    let mut order: Vec<usize> = Vec::with_capacity(src.links.len());
    let mut stack = vec![root];
    while let Some(l) = stack.pop() {
        order.push(l);
        for &ji in children[l].iter().rev() {
            if let Some(child) = link_index.get(src.joints[ji].child.link.as_str()) {
                stack.push(*child);
            }
        }
    }
    if order.len() != src.links.len() {
        let mut reached = vec![false; src.links.len()];
        for &l in &order {
            reached[l] = true;
        }
        let stray = (0..src.links.len()).find(|&l| !reached[l]).unwrap_or(0);
        return Err(RobotError::Cycle(find_cycle(stray, &parent_of, &src.links)));
    }

    let mut new_id = vec![0usize; src.links.len()];
    for (new, &old) in order.iter().enumerate() {
        new_id[old] = new;
    }

    let mut links = Vec::with_capacity(order.len());
    for &old in &order {
        let l = &src.links[old];
        let (shapes, meshes) = collisions(l)?;
        links.push(Link {
            name: l.name.clone(),
            parent_joint: None,
            child_joints: Vec::new(),
            inertial: inertial(l)?,
            collisions: shapes,
            unsupported_meshes: meshes,
        });
    }

    let mut joints = Vec::with_capacity(order.len().saturating_sub(1));
    let mut movable = Vec::new();
    for &old_child in order.iter().skip(1) {
        let ji = parent_joint[old_child].unwrap_or_default();
        let parent_old = parent_of[old_child].unwrap_or_default();
        let j = &src.joints[ji];
        let (kind, limits) = joint_kind_and_limits(j)?;
        let id = JointId(joints.len());
        let dof_index = if kind.is_movable() {
            movable.push(id);
            Some(movable.len() - 1)
        } else {
            None
        };
        let (parent, child) = (LinkId(new_id[parent_old]), LinkId(new_id[old_child]));
        links[child.0].parent_joint = Some(id);
        links[parent.0].child_joints.push(id);
        joints.push(Joint {
            name: j.name.clone(),
            kind,
            parent,
            child,
            origin: pose(&format!("joint '{}'", j.name), &j.origin)?,
            limits,
            dof_index,
        });
    }

    let link_names = links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.clone(), LinkId(i)))
        .collect();
    let joint_names = joints
        .iter()
        .enumerate()
        .map(|(i, j)| (j.name.clone(), JointId(i)))
        .collect();
    let mut robot = Robot {
        name: src.name.clone(),
        ik_excluded: vec![false; joints.len()],
        reach: Vec::new(),
        links,
        joints,
        movable,
        link_names,
        joint_names,
    };
    robot.reach = reach_bounds(&robot);
    Ok(robot)
}
