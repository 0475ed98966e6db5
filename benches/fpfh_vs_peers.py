#!/usr/bin/env python3
"""Peer benchmark: `d3former register --method fpfh` against classical peers.

- `open3d`: Open3D's FPFH + RANSAC with its global-registration tutorial parameters
  (normals radius 2v / 30 nn, FPFH radius 5v / 100 nn, mutual filter, RANSAC with
  edge-length 0.9 and distance 1.5v checkers, 100k iterations / 0.999 confidence);
- `kiss-matcher`: KISS-Matcher (pip `kiss-matcher`) with its defaults for the voxel size
  (`KISSMatcherConfig(v)`: faster-PFH, ROBIN pruning, GNC solver).

Every method gets the same voxel size. Times are wall-clock per registration (files in,
pose out), median over --repeat runs, in one run of this script so the machine state is
the same for all. With `--turns K` the source is also turned about its centroid by K
seeded uniform rotations (the ground truth follows), and the table counts how many of the
1 + K pairs each method registers (RRE < 5 deg and RTE < 0.2 m indoors / 2 m outdoors).

    pip install numpy kiss-matcher open3d   # (Open3D needs libusb-1.0-0 and libgomp1)
    cargo build --release -p d3former
    python3 benches/fpfh_vs_peers.py [--pair 3dmatch|lidar] [--peers open3d,kiss-matcher]
        [--repeat 5] [--turns K]
"""
import argparse
import json
import os
import statistics
import subprocess
import time

import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DATA = os.path.join(ROOT, "..", "shared", "data", "real")
PAIRS = {
    "3dmatch": dict(
        source=os.path.join(DATA, "3dmatch-redkitchen-0-6", "source_cloud_bin_6.npy"),
        target=os.path.join(DATA, "3dmatch-redkitchen-0-6", "target_cloud_bin_0.npy"),
        gt=os.path.join(DATA, "3dmatch-redkitchen-0-6", "T_target_source.txt"),
        voxel=0.05,
    ),
    "lidar": dict(
        source=os.path.join(DATA, "lidar-urban-pair", "source.pcd"),
        target=os.path.join(DATA, "lidar-urban-pair", "target.pcd"),
        gt=os.path.join(DATA, "lidar-urban-pair", "T_target_source.txt"),
        voxel=0.3,
    ),
}


def read_points(path):
    """x y z of a .npy or a binary / ascii float PCD (the files in ../shared/data/real)."""
    if path.endswith(".npy"):
        return np.load(path).astype(np.float64)[:, :3]
    with open(path, "rb") as f:
        data = f.read()
    header, fields, sizes, points = {}, [], [], 0
    at = 0
    while True:
        end = data.index(b"\n", at)
        line = data[at:end].decode().strip()
        at = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key] = vals
        if key == "DATA":
            break
    fields, sizes = header["FIELDS"], [int(s) for s in header["SIZE"]]
    points = int(header["POINTS"][0])
    assert all(t == "F" for t in header["TYPE"]) and all(s == 4 for s in sizes)
    if header["DATA"][0] == "binary":
        arr = np.frombuffer(data[at:at + 4 * len(fields) * points], dtype="<f4")
    else:
        arr = np.array(data[at:].decode().split(), dtype=np.float32)
    arr = arr.reshape(points, len(fields))
    xyz = arr[:, [fields.index(c) for c in "xyz"]].astype(np.float64)
    return xyz[np.isfinite(xyz).all(axis=1)]


def uniform_rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def errors(t_est, t_gt):
    r = t_est[:3, :3].T @ t_gt[:3, :3]
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos))), float(np.linalg.norm(t_est[:3, 3] - t_gt[:3, 3]))


def open3d_register(source_path, target_path, voxel, seed):
    import open3d as o3d

    o3d.utility.random.seed(seed)
    feats = []
    for path in (source_path, target_path):
        pcd = o3d.geometry.PointCloud()
        pcd.points = o3d.utility.Vector3dVector(read_points(path))
        pcd = pcd.voxel_down_sample(voxel)
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        fpfh = o3d.pipelines.registration.compute_fpfh_feature(
            pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)
        )
        feats.append((pcd, fpfh))
    (src, src_f), (tgt, tgt_f) = feats
    dist = 1.5 * voxel
    reg = o3d.pipelines.registration
    result = reg.registration_ransac_based_on_feature_matching(
        src, tgt, src_f, tgt_f, True, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(100000, 0.999),
    )
    return np.asarray(result.transformation)


def kiss_matcher_register(source_path, target_path, voxel):
    import kiss_matcher

    src = read_points(source_path).astype(np.float32)
    tgt = read_points(target_path).astype(np.float32)
    matcher = kiss_matcher.KISSMatcher(kiss_matcher.KISSMatcherConfig(voxel))
    sol = matcher.estimate(src, tgt)
    t = np.eye(4)
    t[:3, :3] = np.asarray(sol.rotation)
    t[:3, 3] = np.asarray(sol.translation).ravel()
    return t


def d3former_register(binary, source_path, target_path, voxel):
    out = subprocess.run(
        [binary, "register", source_path, target_path, "--method", "fpfh",
         "--estimator", "ransac", "--voxel-size", str(voxel), "--json"],
        check=True, capture_output=True, text=True,
    )
    return np.array(json.loads(out.stdout)["T_target_source"])


PEERS = {
    "open3d": lambda pair, src: open3d_register(src, pair["target"], pair["voxel"], 0),
    "kiss-matcher": lambda pair, src: kiss_matcher_register(src, pair["target"], pair["voxel"]),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pair", choices=sorted(PAIRS), default="3dmatch")
    ap.add_argument("--peers", default="open3d", help="comma-separated: " + ", ".join(PEERS))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--turns", type=int, default=0, help="also K seeded turns of the source")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--binary", default=os.path.join(ROOT, "target", "release", "d3former"))
    args = ap.parse_args()
    pair = PAIRS[args.pair]
    t_gt = np.loadtxt(pair["gt"])
    rte_max = 0.2 if args.pair == "3dmatch" else 2.0
    # The source and its turned copies (T_gt' = T_gt M^-1), as .npy for every method.
    tmp = tempfile.TemporaryDirectory()
    pts = read_points(pair["source"])
    centre = pts.mean(axis=0)
    rng = np.random.default_rng(args.seed)
    sources = []
    for k in range(1 + args.turns):
        m = np.eye(4)
        if k > 0:
            m[:3, :3] = uniform_rotation(rng)
            m[:3, 3] = centre - m[:3, :3] @ centre
        path = pair["source"] if k == 0 else os.path.join(tmp.name, f"turn{k}.npy")
        if k > 0:
            np.save(path, (pts @ m[:3, :3].T + m[:3, 3]).astype(np.float32))
        sources.append((path, t_gt @ np.linalg.inv(m)))
    methods = [("d3former", lambda src: d3former_register(args.binary, src, pair["target"], pair["voxel"]))]
    for name in [p for p in args.peers.split(",") if p]:
        methods.append((name, lambda src, f=PEERS[name]: f(pair, src)))
    rows = []
    for name, fn in methods:
        times, errs = [], []
        for k, (src, gt) in enumerate(sources):
            for _ in range(args.repeat if k == 0 else 1):
                t0 = time.perf_counter()
                t_est = fn(src)
                times.append((time.perf_counter() - t0) * 1e3)
                errs.append((k, errors(t_est, gt)))
        plain = [e for k, e in errs if k == 0]
        rre = statistics.median(e[0] for e in plain)
        rte = statistics.median(e[1] for e in plain)
        # Registered: the first estimate of each of the 1 + K pairs.
        first = {k: e for k, e in reversed(errs)}
        ok = sum(e[0] < 5 and e[1] < rte_max for e in first.values())
        rows.append((name, statistics.median(times), rre, rte, ok, len(first)))
    print(f"pair: {args.pair}  voxel: {pair['voxel']} m  repeats: {args.repeat}  turns: {args.turns}  "
          f"threads: {os.cpu_count()}")
    print(f"{'method':<13} {'median ms':>10} {'RRE deg':>9} {'RTE m':>8} {'registered':>11}")
    for name, ms, rre, rte, ok, n in rows:
        print(f"{name:<13} {ms:>10.1f} {rre:>9.3f} {rte:>8.3f} {ok:>7}/{n}")
    for name, ms, *_ in rows[1:]:
        print(f"speed-up d3former / {name}: {ms / rows[0][1]:.2f}x")


if __name__ == "__main__":
    main()
