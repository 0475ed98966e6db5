#!/usr/bin/env python3
"""Peer benchmark: `d3former register --method fpfh` against Open3D's FPFH + RANSAC.

Both sides use the same voxel size and Open3D's global-registration tutorial parameters
(normals radius 2v / 30 nn, FPFH radius 5v / 100 nn, mutual filter, RANSAC with
edge-length 0.9 and distance 1.5v checkers, 100k iterations / 0.999 confidence).
Times are wall-clock per registration (files in, pose out), median over --repeat runs,
in the same process run so the machine state is the same for both.

    pip install open3d numpy   # (Open3D needs libusb-1.0-0 and libgomp1 on Debian)
    cargo build --release -p d3former
    python3 benches/fpfh_vs_open3d.py [--pair 3dmatch|lidar] [--repeat 5]
"""
import argparse
import json
import os
import statistics
import subprocess
import time

import numpy as np
import open3d as o3d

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


def load(path):
    if path.endswith(".npy"):
        pcd = o3d.geometry.PointCloud()
        pcd.points = o3d.utility.Vector3dVector(np.load(path))
        return pcd
    return o3d.io.read_point_cloud(path)


def errors(t_est, t_gt):
    r = t_est[:3, :3].T @ t_gt[:3, :3]
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos))), float(np.linalg.norm(t_est[:3, 3] - t_gt[:3, 3]))


def open3d_register(source_path, target_path, voxel, seed):
    o3d.utility.random.seed(seed)
    feats = []
    for path in (source_path, target_path):
        pcd = load(path).voxel_down_sample(voxel)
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


def d3former_register(binary, source_path, target_path, voxel):
    out = subprocess.run(
        [binary, "register", source_path, target_path, "--method", "fpfh",
         "--estimator", "ransac", "--voxel-size", str(voxel), "--json"],
        check=True, capture_output=True, text=True,
    )
    return np.array(json.loads(out.stdout)["T_target_source"])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pair", choices=sorted(PAIRS), default="3dmatch")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--binary", default=os.path.join(ROOT, "target", "release", "d3former"))
    args = ap.parse_args()
    pair = PAIRS[args.pair]
    t_gt = np.loadtxt(pair["gt"])
    rows = []
    for name, fn in (
        ("open3d", lambda: open3d_register(pair["source"], pair["target"], pair["voxel"], 0)),
        ("d3former", lambda: d3former_register(args.binary, pair["source"], pair["target"], pair["voxel"])),
    ):
        times, errs = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            t_est = fn()
            times.append((time.perf_counter() - t0) * 1e3)
            errs.append(errors(t_est, t_gt))
        rre = statistics.median(e[0] for e in errs)
        rte = statistics.median(e[1] for e in errs)
        ok = sum(e[0] < 5 and e[1] < (0.2 if args.pair == "3dmatch" else 2.0) for e in errs)
        rows.append((name, statistics.median(times), rre, rte, ok))
    print(f"pair: {args.pair}  voxel: {pair['voxel']} m  repeats: {args.repeat}  threads: {os.cpu_count()}")
    print(f"{'method':<10} {'median ms':>10} {'RRE deg':>9} {'RTE m':>8} {'registered':>11}")
    for name, ms, rre, rte, ok in rows:
        print(f"{name:<10} {ms:>10.1f} {rre:>9.3f} {rte:>8.3f} {ok:>7}/{args.repeat}")
    print(f"speed-up d3former / open3d: {rows[0][1] / rows[1][1]:.2f}x")


if __name__ == "__main__":
    main()
