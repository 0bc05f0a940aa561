#!/usr/bin/env python3
"""Writes ur5.urdf and ur5_with_gripper.urdf beside this script.

Run (any Python 3, no packages):  python3 crates/robot/assets/generate.py

The URDF files are the assets poco-robot embeds; this script is their source so that the numbers
derived from the chosen geometry (inertia tensors of solid cylinders and boxes) are computed, not
typed. The kinematics follow the classic ROS-Industrial `ur5_robot.urdf` layout, written from the
UR5 (CB3) DH parameters:

    d1 0.089159, a2 -0.425, a3 -0.39225, d4 0.10915, d5 0.09465, d6 0.0823 m,
    alpha = [pi/2, 0, 0, pi/2, -pi/2, 0], all theta offsets 0.

base_link is the DH base frame rotated by pi about z (the ROS convention); the link `base` is the
DH / controller base frame. Masses are the published ones; centres of mass and inertias are those
of a solid cylinder (box for the gripper) of that mass filling the link's main collision primitive,
a stand-in because the published centres of mass are not reproduced here.
"""

import math
import os

PI = math.pi
HALF_PI = math.pi / 2.0

# DH parameters of the UR5 (CB3).
D1, A2, A3, D4, D5, D6 = 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823
# The ROS layout splits d4 into three lateral offsets: shoulder 0.13585, elbow -0.1197, wrist 0.093.
SHOULDER_OFFSET, ELBOW_OFFSET = 0.13585, -0.1197
WRIST_OFFSET = D4 - SHOULDER_OFFSET - ELBOW_OFFSET  # 0.093

# Gripper geometry (metres). Fingers slide along the gripper's y axis; q = 0 is closed (the two
# gels touch on the centre plane), q = FINGER_STROKE is fully open (2 * 42.5 = 85 mm between gels).
FINGER_STROKE = 0.0425
PALM_DEPTH = 0.08  # from the tool flange to the palm face, along the approach axis
FINGER_LENGTH = 0.06
FINGER_WIDTH = 0.02
FINGER_THICKNESS = 0.008
PAD_THICKNESS = 0.004
GEL_WIDTH = 0.012  # along the image u axis
GEL_HEIGHT = 0.016  # along the image v axis (along the finger)
PAD_CENTRE = 0.05  # from the finger's base (on the palm face) to the gel centre
GRIPPER_MASS, FINGER_MASS, PAD_MASS = 0.9, 0.05, 0.005


def f(x):
    """Shortest decimal that round-trips, with -0 normalised."""
    if x == 0.0:
        return "0"
    return repr(float(x))


def v3(a, b, c):
    return f"{f(a)} {f(b)} {f(c)}"


def cylinder_inertia(m, r, length):
    ixx = m * (3.0 * r * r + length * length) / 12.0
    return ixx, ixx, m * r * r / 2.0


def box_inertia(m, sx, sy, sz):
    return (m * (sy * sy + sz * sz) / 12.0, m * (sx * sx + sz * sz) / 12.0, m * (sx * sx + sy * sy) / 12.0)


def inertial(mass, xyz, rpy, diag):
    ixx, iyy, izz = diag
    return (
        "    <inertial>\n"
        f'      <origin xyz="{v3(*xyz)}" rpy="{v3(*rpy)}"/>\n'
        f'      <mass value="{f(mass)}"/>\n'
        f'      <inertia ixx="{f(ixx)}" ixy="0" ixz="0" iyy="{f(iyy)}" iyz="0" izz="{f(izz)}"/>\n'
        "    </inertial>\n"
    )


def collision(name, xyz, rpy, geometry):
    return (
        f'    <collision name="{name}">\n'
        f'      <origin xyz="{v3(*xyz)}" rpy="{v3(*rpy)}"/>\n'
        f"      <geometry>{geometry}</geometry>\n"
        "    </collision>\n"
    )


def cyl(r, length):
    return f'<cylinder radius="{f(r)}" length="{f(length)}"/>'


def box(sx, sy, sz):
    return f'<box size="{v3(sx, sy, sz)}"/>'


def link(name, body=""):
    if not body:
        return f'  <link name="{name}"/>\n'
    return f'  <link name="{name}">\n{body}  </link>\n'


def cylinder_link(name, mass, main, extra=()):
    """A link whose inertia is a solid cylinder filling its main collision cylinder."""
    r, length, xyz, rpy = main
    body = inertial(mass, xyz, rpy, cylinder_inertia(mass, r, length))
    body += collision(f"{name}_main", xyz, rpy, cyl(r, length))
    for i, (er, el, exyz, erpy) in enumerate(extra):
        body += collision(f"{name}_extra{i}", exyz, erpy, cyl(er, el))
    return link(name, body)


def joint(name, kind, parent, child, xyz, rpy, axis=None, limit=None):
    s = f'  <joint name="{name}" type="{kind}">\n'
    s += f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
    s += f'    <origin xyz="{v3(*xyz)}" rpy="{v3(*rpy)}"/>\n'
    if axis is not None:
        s += f'    <axis xyz="{v3(*axis)}"/>\n'
    if limit is not None:
        lo, hi, effort, velocity = limit
        s += f'    <limit lower="{f(lo)}" upper="{f(hi)}" effort="{f(effort)}" velocity="{f(velocity)}"/>\n'
    s += "  </joint>\n"
    return s


ALONG_Y = (HALF_PI, 0.0, 0.0)  # rotates a z-aligned cylinder onto the y axis
NONE = (0.0, 0.0, 0.0)


def ur5_body():
    two_pi = 2.0 * PI
    big, small = 150.0, 28.0  # N m
    s = ""
    s += cylinder_link("base_link", 4.0, (0.075, 0.08, (0, 0, 0.04), NONE))
    s += link("base")
    s += cylinder_link(
        "shoulder_link", 3.7, (0.06, 0.135, (0, 0, 0), NONE), [(0.06, 0.09, (0, 0.06, 0), ALONG_Y)]
    )
    s += cylinder_link(
        "upper_arm_link",
        8.393,
        (0.05, -A2, (0, 0, -A2 / 2.0), NONE),
        [(0.06, 0.11, (0, 0, 0), ALONG_Y)],
    )
    s += cylinder_link(
        "forearm_link",
        2.275,
        (0.04, -A3, (0, 0, -A3 / 2.0), NONE),
        [(0.05, 0.1, (0, 0, 0), ALONG_Y)],
    )
    s += cylinder_link("wrist_1_link", 1.219, (0.04, 0.12, (0, 0.035, 0), ALONG_Y))
    s += cylinder_link("wrist_2_link", 1.219, (0.04, 0.12, (0, 0, 0.035), NONE))
    s += cylinder_link("wrist_3_link", 0.1879, (0.0375, 0.06, (0, D6 - 0.03, 0), ALONG_Y))
    s += link("ee_link")
    s += link("tool0")

    s += joint("base_link-base_fixed_joint", "fixed", "base_link", "base", (0, 0, 0), (0, 0, -PI))
    s += joint(
        "shoulder_pan_joint", "revolute", "base_link", "shoulder_link", (0, 0, D1), NONE,
        (0, 0, 1), (-two_pi, two_pi, big, PI),
    )
    s += joint(
        "shoulder_lift_joint", "revolute", "shoulder_link", "upper_arm_link",
        (0, SHOULDER_OFFSET, 0), (0, HALF_PI, 0), (0, 1, 0), (-two_pi, two_pi, big, PI),
    )
    s += joint(
        "elbow_joint", "revolute", "upper_arm_link", "forearm_link", (0, ELBOW_OFFSET, -A2), NONE,
        (0, 1, 0), (-PI, PI, big, PI),
    )
    s += joint(
        "wrist_1_joint", "revolute", "forearm_link", "wrist_1_link", (0, 0, -A3), (0, HALF_PI, 0),
        (0, 1, 0), (-two_pi, two_pi, small, PI),
    )
    s += joint(
        "wrist_2_joint", "revolute", "wrist_1_link", "wrist_2_link", (0, WRIST_OFFSET, 0), NONE,
        (0, 0, 1), (-two_pi, two_pi, small, PI),
    )
    s += joint(
        "wrist_3_joint", "revolute", "wrist_2_link", "wrist_3_link", (0, 0, D5), NONE,
        (0, 1, 0), (-two_pi, two_pi, small, PI),
    )
    s += joint("ee_fixed_joint", "fixed", "wrist_3_link", "ee_link", (0, D6, 0), (0, 0, HALF_PI))
    s += joint(
        "wrist_3_link-tool0_fixed_joint", "fixed", "wrist_3_link", "tool0", (0, D6, 0),
        (-HALF_PI, 0, 0),
    )
    return s


def finger_link(name):
    body_y = PAD_THICKNESS + FINGER_THICKNESS / 2.0
    xyz = (0, body_y, FINGER_LENGTH / 2.0)
    dims = (FINGER_WIDTH, FINGER_THICKNESS, FINGER_LENGTH)
    s = inertial(FINGER_MASS, xyz, NONE, box_inertia(FINGER_MASS, *dims))
    s += collision(f"{name}_body", xyz, NONE, box(*dims))
    return link(name, s)


def pad_link(name):
    # In the pad frame: x = image u, y = image v, z = outward gel normal; the gel body lies behind
    # the surface, at -PAD_THICKNESS <= z <= 0.
    xyz = (0, 0, -PAD_THICKNESS / 2.0)
    dims = (GEL_WIDTH, GEL_HEIGHT, PAD_THICKNESS)
    s = inertial(PAD_MASS, xyz, NONE, box_inertia(PAD_MASS, *dims))
    s += collision(f"{name}_gel", xyz, NONE, box(*dims))
    return link(name, s)


def gripper_body():
    s = ""
    dims = (0.06, 0.12, PALM_DEPTH)
    xyz = (0, 0, PALM_DEPTH / 2.0)
    body = inertial(GRIPPER_MASS, xyz, NONE, box_inertia(GRIPPER_MASS, *dims))
    body += collision("gripper_body", xyz, NONE, box(*dims))
    s += link("gripper_base_link", body)
    s += finger_link("left_finger_link")
    s += finger_link("right_finger_link")
    s += pad_link("left_tactile_pad")
    s += pad_link("right_tactile_pad")
    s += link("tcp")
    s += joint("tool0-gripper_fixed_joint", "fixed", "tool0", "gripper_base_link", (0, 0, 0), NONE)
    finger_limit = (0.0, FINGER_STROKE, 100.0, 0.1)
    s += joint(
        "left_finger_joint", "prismatic", "gripper_base_link", "left_finger_link",
        (0, 0, PALM_DEPTH), NONE, (0, 1, 0), finger_limit,
    )
    # The right finger's frame is the left one's turned by pi about the approach axis, so the two
    # fingers are described by the same geometry and both open with positive q.
    s += joint(
        "right_finger_joint", "prismatic", "gripper_base_link", "right_finger_link",
        (0, 0, PALM_DEPTH), (0, 0, PI), (0, 1, 0), finger_limit,
    )
    s += joint(
        "left_finger-pad_fixed_joint", "fixed", "left_finger_link", "left_tactile_pad",
        (0, 0, PAD_CENTRE), (HALF_PI, 0, 0),
    )
    s += joint(
        "right_finger-pad_fixed_joint", "fixed", "right_finger_link", "right_tactile_pad",
        (0, 0, PAD_CENTRE), (HALF_PI, 0, 0),
    )
    s += joint(
        "gripper-tcp_fixed_joint", "fixed", "gripper_base_link", "tcp",
        (0, 0, PALM_DEPTH + PAD_CENTRE), NONE,
    )
    return s


HEADER = """<?xml version="1.0"?>
<!-- Generated by generate.py in this folder; edit that script, not this file. -->
<!-- UR5 (CB3) from its DH parameters, in the ROS-Industrial ur5_robot.urdf layout. -->
"""


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    arm = ur5_body()
    with open(os.path.join(here, "ur5.urdf"), "w") as fh:
        fh.write(HEADER + '<robot name="ur5">\n' + arm + "</robot>\n")
    with open(os.path.join(here, "ur5_with_gripper.urdf"), "w") as fh:
        fh.write(
            HEADER
            + "<!-- With a two-finger parallel gripper carrying a visuotactile pad on each finger. -->\n"
            + '<robot name="ur5_with_gripper">\n'
            + arm
            + gripper_body()
            + "</robot>\n"
        )


if __name__ == "__main__":
    main()
