#!/usr/bin/env python3
"""Export poco episodes (as JSON) to a ROS 2 bag (MCAP storage, CDR) with the `rosbags` package.

The bag is what a ROS 2 robot would record: every message is built from the ROS 2 Humble message
definitions of rosbags' typestore and serialised to CDR by rosbags, independently of poco.

    /robot/ee_pose          geometry_msgs/msg/PoseStamped    state pose
    /robot/ee_target        geometry_msgs/msg/PoseStamped    action pose
    /joint_states           sensor_msgs/msg/JointState       state gripper (joint "finger_joint")
    /gripper/command        std_msgs/msg/Float32MultiArray   action gripper (element 0)
    /camera/points          sensor_msgs/msg/PointCloud2      x, y, z float32 at offsets 4, 8, 12
                                                             (an `intensity` first), point_step 20
    /camera/image           sensor_msgs/msg/Image            bgr8 (--png-camera: CompressedImage, png)
    /tactile/{left,right}/image    sensor_msgs/msg/Image     rgb8 gel images
    /tactile/{left,right}/markers  std_msgs/msg/Float32MultiArray [rows, cols, 4]
    /ft_sensor              geometry_msgs/msg/WrenchStamped  wrist force/torque (steps with a
                                                             "wrench"; --synthetic: with --wrench)

Usage:
    python write_rosbag2.py EPISODES.json OUT_BAG_DIR [--gap-s 2.0] [--drop-clouds E:S,...]
        [--omit TOPIC@E] [--jitter-ms 3] [--repeat N] [--png-camera] [--marker-topic]
        [--cloud-markers full|current] [--depth 16UC1|32FC1] [--damage-wrench E:S:truncate|nan]
    python write_rosbag2.py --synthetic EPISODES:STEPS OUT_BAG_DIR [--cloud-points 30000]
        [--camera 320x240] [--gel 160x120] [--wrench]  # large generated bags (streaming measurement)

EPISODES.json: {"episodes": [{"dt": 0.1, "steps": [{"state_pos": [3], "state_quat": [x,y,z,w],
"state_gripper": g, "action_pos": [3], "action_quat": [4], "action_gripper": g,
"points": [[x,y,z],...], "rgb": {"width": w, "height": h, "data": [rgb bytes]},
"tactile": [{"width": w, "height": h, "data": [rgb bytes]}, {...}],
"markers": [{"rows": r, "cols": c, "values": [ref_u, ref_v, cur_u, cur_v, ...]}, {...}],
"wrench": {"force": [3], "torque": [3]} (optional)}]}]}

Episodes follow each other with a pause of --gap-s seconds. Header stamps are on the ticks (the
camera and clouds --jitter-ms later); log times are 20 ms after the stamps (recording latency),
except for Float32MultiArray, which has no header and is logged at its tick. --repeat N writes
the episodes N times over. --damage-wrench E:S:truncate writes the WrenchStamped of episode E step
S cut 8 bytes short, E:S:nan with a NaN force x (malformed-message tests). --synthetic generates EPISODES episodes of STEPS steps of random
content at the given sizes instead of reading JSON (docs/data.md, "Streaming").

Used by crates/import/tests/rosbag2.rs (through poco_data::testing::interop_python).
"""

import argparse
import json
import struct
import zlib

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
LATENCY_NS = 20_000_000


def stamp(ns):
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ns, frame):
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame)


def pose(ns, pos, quat):
    P = T["geometry_msgs/msg/Pose"]
    return T["geometry_msgs/msg/PoseStamped"](
        header=header(ns, "base_link"),
        pose=P(
            position=T["geometry_msgs/msg/Point"](x=pos[0], y=pos[1], z=pos[2]),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=quat[0], y=quat[1], z=quat[2], w=quat[3]
            ),
        ),
    )


def wrench(ns, force, torque):
    V = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/WrenchStamped"](
        header=header(ns, "ft_sensor"),
        wrench=T["geometry_msgs/msg/Wrench"](
            force=V(x=force[0], y=force[1], z=force[2]),
            torque=V(x=torque[0], y=torque[1], z=torque[2]),
        ),
    )


def multi_array(values, dims):
    L = T["std_msgs/msg/MultiArrayLayout"]
    D = T["std_msgs/msg/MultiArrayDimension"]
    stride = []
    acc = 1
    for d in reversed(dims):
        acc *= d[1]
        stride.append(acc)
    stride.reverse()
    return T["std_msgs/msg/Float32MultiArray"](
        layout=L(dim=[D(label=l, size=s, stride=st) for (l, s), st in zip(dims, stride)], data_offset=0),
        data=np.array(values, dtype=np.float32),
    )


def image(ns, frame, width, height, rgb, encoding):
    px = np.array(rgb, dtype=np.uint8).reshape(height, width, 3)
    if encoding == "bgr8":
        px = px[:, :, ::-1]
    return T["sensor_msgs/msg/Image"](
        header=header(ns, frame), height=height, width=width, encoding=encoding,
        is_bigendian=0, step=width * 3, data=np.ascontiguousarray(px).reshape(-1),
    )


def png_bytes(width, height, rgb):
    """A plain 8-bit RGB PNG (zlib from the standard library; any PNG reader decodes it)."""
    px = np.asarray(rgb, dtype=np.uint8).reshape(height, width * 3)
    raw = b"".join(b"\x00" + row.tobytes() for row in px)

    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw))
            + chunk(b"IEND", b""))


def compressed_png(ns, frame, width, height, rgb):
    return T["sensor_msgs/msg/CompressedImage"](
        header=header(ns, frame), format="png",
        data=np.frombuffer(png_bytes(width, height, rgb), dtype=np.uint8),
    )


def marker_cloud(ns, frame, rows, cols, values, with_reference):
    """Markers as an organized PointCloud2: float32 x, y (current u, v) and x0, y0 (reference)."""
    F = T["sensor_msgs/msg/PointField"]
    v = np.asarray(values, dtype=np.float32).reshape(rows * cols, 4)
    cols_ = [v[:, 2], v[:, 3]] + ([v[:, 0], v[:, 1]] if with_reference else [])
    names = ["x", "y"] + (["x0", "y0"] if with_reference else [])
    rec = np.stack(cols_, axis=1).astype(np.float32)
    step = 4 * len(names)
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(ns, frame), height=rows, width=cols,
        fields=[F(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(names)],
        is_bigendian=False, point_step=step, row_step=step * cols,
        data=np.frombuffer(rec.tobytes(), dtype=np.uint8), is_dense=True,
    )


def cloud(ns, points):
    F = T["sensor_msgs/msg/PointField"]
    fields = [
        F(name="intensity", offset=0, datatype=7, count=1),
        F(name="x", offset=4, datatype=7, count=1),
        F(name="y", offset=8, datatype=7, count=1),
        F(name="z", offset=12, datatype=7, count=1),
    ]
    step = 20  # 4 bytes of padding at the end
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    rec = np.zeros((len(pts), 5), dtype=np.float32)
    rec[:, 0] = np.arange(len(pts), dtype=np.float32)
    rec[:, 1:4] = pts
    buf = rec.tobytes()
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(ns, "camera"), height=1, width=len(points), fields=fields,
        is_bigendian=False, point_step=step, row_step=step * len(points),
        data=np.frombuffer(buf, dtype=np.uint8), is_dense=True,
    )


class LazySteps:
    """Steps generated on demand, so a large bag never sits in memory."""

    def __init__(self, n, make):
        self.n, self.make = n, make

    def __len__(self):
        return self.n

    def __iter__(self):
        return (self.make(i) for i in range(self.n))


def synthetic(a):
    n_episodes, n_steps = (int(x) for x in a.episodes.split(":"))
    cw, ch = (int(x) for x in a.camera.split("x"))
    gw, gh = (int(x) for x in a.gel.split("x"))
    rng = np.random.default_rng(0)
    rows, cols = 11, 11
    ref = [(c + 0.5, r + 0.5) for r in range(rows) for c in range(cols)]

    def step(i):
        q = [0.0, 0.0, float(np.sin(0.01 * i)), float(np.cos(0.01 * i))]
        markers = [v for (u, w) in ref for v in (u, w, u + 0.01, w)]
        return {
            "state_pos": [0.001 * i, 0.0, 0.3], "state_quat": q, "state_gripper": 0.04,
            "action_pos": [0.001 * i + 0.001, 0.0, 0.3], "action_quat": q, "action_gripper": 0.5,
            "points": rng.uniform(-0.5, 0.5, size=(a.cloud_points, 3)).astype(np.float32),
            "rgb": {"width": cw, "height": ch, "data": rng.integers(0, 256, cw * ch * 3, dtype=np.uint8)},
            "tactile": [{"width": gw, "height": gh, "data": rng.integers(0, 256, gw * gh * 3, dtype=np.uint8)}
                        for _ in range(2)],
            "markers": [{"rows": rows, "cols": cols, "values": markers} for _ in range(2)],
            **({"wrench": {"force": [0.1 * np.sin(0.1 * i), 0.0, -5.0 - 0.01 * i],
                           "torque": [0.0, 0.02 * np.cos(0.1 * i), 0.0]}} if a.wrench else {}),
        }

    return [{"dt": 0.1, "steps": LazySteps(n_steps, step)} for _ in range(n_episodes)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("episodes")
    ap.add_argument("out")
    ap.add_argument("--gap-s", type=float, default=2.0)
    ap.add_argument("--jitter-ms", type=float, default=3.0)
    ap.add_argument("--drop-clouds", default="")
    ap.add_argument("--omit", default="")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--synthetic", action="store_true")
    ap.add_argument("--marker-topic", action="store_true",
                    help="a std_msgs/msg/String on /episode/start at each episode's first tick")
    ap.add_argument("--cloud-markers", choices=["full", "current"],
                    help="markers as PointCloud2: x, y, x0, y0 (full) or x, y only (current)")
    ap.add_argument("--depth", choices=["16UC1", "32FC1"],
                    help="also /camera/depth: an 8 x 6 depth image of a plane 0.5 m away "
                         "(pixel (0, 0) has no return)")
    ap.add_argument("--png-camera", action="store_true",
                    help="/camera/image as sensor_msgs/msg/CompressedImage (png)")
    ap.add_argument("--wrench", action="store_true",
                    help="--synthetic: also a wrist wrench on /ft_sensor")
    ap.add_argument("--damage-wrench", default="",
                    help="E:S:truncate or E:S:nan: a malformed WrenchStamped at episode E step S")
    ap.add_argument("--cloud-points", type=int, default=30000)
    ap.add_argument("--camera", default="320x240")
    ap.add_argument("--gel", default="160x120")
    a = ap.parse_args()
    if a.synthetic:
        episodes = synthetic(a)
    else:
        episodes = json.load(open(a.episodes))["episodes"] * a.repeat
    drops = {tuple(int(x) for x in d.split(":")) for d in a.drop_clouds.split(",") if d}
    omit = {}
    if a.omit:
        topic, e = a.omit.split("@")
        omit[int(e)] = topic
    jitter = int(a.jitter_ms * 1e6)
    damage = {}
    if a.damage_wrench:
        e, s, kind = a.damage_wrench.split(":")
        damage[(int(e), int(s))] = kind
    has_wrench = a.wrench if a.synthetic else any(
        "wrench" in st for ep in episodes for st in ep["steps"])

    topics = {
        "/robot/ee_pose": "geometry_msgs/msg/PoseStamped",
        "/robot/ee_target": "geometry_msgs/msg/PoseStamped",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/gripper/command": "std_msgs/msg/Float32MultiArray",
        "/camera/points": "sensor_msgs/msg/PointCloud2",
        "/camera/image": "sensor_msgs/msg/CompressedImage" if a.png_camera else "sensor_msgs/msg/Image",
        "/tactile/left/image": "sensor_msgs/msg/Image",
        "/tactile/left/markers": "std_msgs/msg/Float32MultiArray",
        "/tactile/right/image": "sensor_msgs/msg/Image",
        "/tactile/right/markers": "std_msgs/msg/Float32MultiArray",
    }
    if a.marker_topic:
        topics["/episode/start"] = "std_msgs/msg/String"
    if a.depth:
        topics["/camera/depth"] = "sensor_msgs/msg/Image"
    if has_wrench:
        topics["/ft_sensor"] = "geometry_msgs/msg/WrenchStamped"
    if a.cloud_markers:
        for side in ["left", "right"]:
            topics[f"/tactile/{side}/markers"] = "sensor_msgs/msg/PointCloud2"
    with Writer(a.out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {t: w.add_connection(t, ty, typestore=TS) for t, ty in topics.items()}

        def put(topic, ns, msg, log_ns=None):
            data = msg if isinstance(msg, bytes) else TS.serialize_cdr(msg, topics[topic])
            w.write(conns[topic], ns + LATENCY_NS if log_ns is None else log_ns, data)

        t0 = 1_700_000_000 * 1_000_000_000
        for e, ep in enumerate(episodes):
            dt = int(round(ep["dt"] * 1e9))
            if a.marker_topic:
                put("/episode/start", t0, T["std_msgs/msg/String"](data=f"episode {e}"), t0)
            for s, st in enumerate(ep["steps"]):
                ns = t0 + s * dt
                msgs = []
                msgs.append(("/robot/ee_pose", ns, pose(ns, st["state_pos"], st["state_quat"]), None))
                msgs.append(("/robot/ee_target", ns, pose(ns, st["action_pos"], st["action_quat"]), None))
                js = T["sensor_msgs/msg/JointState"](
                    header=header(ns, ""), name=["wrist_joint", "finger_joint"],
                    position=np.array([0.5, st["state_gripper"]], dtype=np.float64),
                    velocity=np.zeros(2), effort=np.zeros(0),
                )
                msgs.append(("/joint_states", ns, js, None))
                msgs.append(("/gripper/command", ns, multi_array([st["action_gripper"]], [("g", 1)]), ns))
                if (e, s) not in drops:
                    msgs.append(("/camera/points", ns + jitter, cloud(ns + jitter, st["points"]), None))
                r = st["rgb"]
                if a.depth:
                    if a.depth == "16UC1":
                        d = np.full((6, 8), 500, dtype="<u2")
                    else:
                        d = np.full((6, 8), 0.5, dtype="<f4")
                    d[0, 0] = 0
                    msgs.append(("/camera/depth", ns + jitter, T["sensor_msgs/msg/Image"](
                        header=header(ns + jitter, "camera_depth_optical_frame"), height=6, width=8,
                        encoding=a.depth, is_bigendian=0, step=8 * d.itemsize,
                        data=np.frombuffer(d.tobytes(), dtype=np.uint8)), None))
                if a.png_camera:
                    cam = compressed_png(ns + jitter, "camera", r["width"], r["height"], r["data"])
                else:
                    cam = image(ns + jitter, "camera", r["width"], r["height"], r["data"], "bgr8")
                msgs.append(("/camera/image", ns + jitter, cam, None))
                for side, tac, mk in zip(["left", "right"], st["tactile"], st["markers"]):
                    msgs.append((f"/tactile/{side}/image", ns,
                                 image(ns, f"gel_{side}", tac["width"], tac["height"], tac["data"], "rgb8"), None))
                    if a.cloud_markers:
                        mc = marker_cloud(ns, f"gel_{side}", mk["rows"], mk["cols"], mk["values"],
                                          a.cloud_markers == "full")
                        msgs.append((f"/tactile/{side}/markers", ns, mc, None))
                    else:
                        msgs.append((f"/tactile/{side}/markers", ns, multi_array(
                            mk["values"], [("rows", mk["rows"]), ("cols", mk["cols"]), ("uv", 4)]), ns))
                if "wrench" in st:
                    force, torque = list(st["wrench"]["force"]), st["wrench"]["torque"]
                    kind = damage.get((e, s))
                    if kind == "nan":
                        force[0] = float("nan")
                    msg = wrench(ns, force, torque)
                    if kind == "truncate":
                        msg = bytes(TS.serialize_cdr(msg, topics["/ft_sensor"]))[:-8]
                    msgs.append(("/ft_sensor", ns, msg, None))
                for topic, ns_, msg, log in msgs:
                    if omit.get(e) == topic:
                        continue
                    put(topic, ns_, msg, log)
            t0 += (len(ep["steps"]) - 1) * dt + int(a.gap_s * 1e9)


if __name__ == "__main__":
    main()
