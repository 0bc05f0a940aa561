#!/usr/bin/env python3
"""Write a replay-buffer zarr store in exactly DP3's layout, with the Python `zarr` package.

The layout and codecs are those of DP3's demonstration scripts and Diffusion Policy's
ReplayBuffer: zarr format 2, a root group with `data/` and `meta/`, every array chunked along the
step axis; `data/point_cloud` float64 [N, P, 6] (xyz + rgb 0-255) compressed with
Blosc(zstd, clevel 3, byte shuffle), `data/state` and `data/action` float32 [N, D] with
ReplayBuffer's default Blosc(lz4, clevel 5, no shuffle), `data/img` uint8 [N, H, W, 3] with
plain Zstd, `meta/episode_ends` int64 [E].

Usage:
    python write_dp3_zarr.py OUT.zarr [--episodes 5,7,3] [--points 16] [--state-dim 9]
        [--action-dim 4] [--img 8] [--seed 0] [--defect NAME] [--values OUT.json]

--values writes every array (as written, before any poco conversion) as JSON so that a test
can compare poco's imported episodes field by field. --defect writes a malformed store:
nan-state, ends-not-increasing, ends-past-n, ends-short, length-mismatch, action-int,
points-2d, img-float.

Used by crates/import/tests/zarr.rs (through poco_data::testing::interop_python).
"""

import argparse
import json
import sys

import numcodecs
import numpy as np
import zarr


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--episodes", default="5,7,3")
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--state-dim", type=int, default=9)
    ap.add_argument("--action-dim", type=int, default=4)
    ap.add_argument("--img", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk", type=int, default=4)
    ap.add_argument("--defect", default="none")
    ap.add_argument("--values")
    a = ap.parse_args()

    lengths = [int(x) for x in a.episodes.split(",")]
    n = sum(lengths)
    rng = np.random.default_rng(a.seed)
    xyz = rng.uniform(-0.5, 0.5, size=(n, a.points, 3))
    rgb = rng.integers(0, 256, size=(n, a.points, 3)).astype(np.float64)
    point_cloud = np.concatenate([xyz, rgb], axis=2)  # float64, as DP3's metaworld script
    state = rng.uniform(-1, 1, size=(n, a.state_dim)).astype(np.float32)
    action = rng.uniform(-1, 1, size=(n, a.action_dim)).astype(np.float32)
    # The gripper command (last action column) in [0, 1], as poco expects after the mapping.
    action[:, -1] = rng.uniform(0, 1, size=n).astype(np.float32)
    img = rng.integers(0, 256, size=(n, a.img, a.img + 2, 3), dtype=np.uint8)
    episode_ends = np.cumsum(lengths).astype(np.int64)

    d = a.defect
    if d == "nan-state":
        state[lengths[0] + 2, 1] = np.nan
    elif d == "ends-not-increasing":
        episode_ends[1] = episode_ends[0]
    elif d == "ends-past-n":
        episode_ends[-1] = n + 5
    elif d == "ends-short":
        episode_ends = episode_ends[:-1]
    elif d == "length-mismatch":
        action = action[:-1]
    elif d == "action-int":
        action = (action * 100).astype(np.int32)
    elif d == "points-2d":
        point_cloud = point_cloud[:, :, 0]
    elif d == "img-float":
        img = img.astype(np.float32)
    elif d != "none":
        sys.exit(f"unknown --defect {d}")

    blosc_zstd = numcodecs.Blosc(cname="zstd", clevel=3, shuffle=numcodecs.Blosc.SHUFFLE)
    blosc_lz4 = numcodecs.Blosc(cname="lz4", clevel=5, shuffle=numcodecs.Blosc.NOSHUFFLE)
    plain_zstd = numcodecs.Zstd(level=3)

    store = zarr.DirectoryStore(a.out)
    root = zarr.group(store=store, overwrite=True)
    data = root.create_group("data")
    meta = root.create_group("meta")

    def put(group, name, value, compressor):
        chunks = (a.chunk,) + value.shape[1:]
        group.create_dataset(
            name, data=value, chunks=chunks, dtype=value.dtype, compressor=compressor, overwrite=True
        )

    put(data, "point_cloud", point_cloud, blosc_zstd)
    put(data, "state", state, blosc_lz4)
    put(data, "action", action, blosc_lz4)
    put(data, "img", img, plain_zstd)
    meta.create_dataset(
        "episode_ends", data=episode_ends, chunks=(100,), dtype=np.int64, compressor=blosc_zstd,
        overwrite=True,
    )

    # Read back with zarr itself: the store is what zarr writes and reads.
    check = zarr.open(a.out, mode="r")
    assert check["data/state"].shape == state.shape

    if a.values:
        with open(a.values, "w") as f:
            json.dump(
                {
                    "episode_ends": episode_ends.tolist(),
                    "point_cloud": point_cloud.tolist(),
                    "state": state.astype(np.float64).tolist(),
                    "action": action.astype(np.float64).tolist(),
                    "img": img.tolist(),
                    "zarr_version": zarr.__version__,
                    "numcodecs_version": numcodecs.__version__,
                },
                f,
            )


if __name__ == "__main__":
    main()
