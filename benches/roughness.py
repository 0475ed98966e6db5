"""How rough real scans are next to the synthetic fragments, at the backbone's first level.

For each cloud: voxelise at 5 cm (10 cm), then per voxel the distance-weighted covariance of
its <= 24 nearest neighbours within 12.5 cm (25 cm), as `common/src/geometry/local_frame.rs`
builds it; prints the surface variation (smallest eigenvalue / sum: 0 on a plane) median,
quartiles and the share of flat points (< 0.01). For pairs: how often the normals (the
smallest eigenvector, signed towards the weighted offsets, the only direction that
`kernel_frame = "cylindrical"` uses) of corresponding points agree within 30 deg under the
GT, signed and as lines. Then the surface variation of synthetic fragments with Gaussian
noise per raw point, the training augmentation's knob.

Usage: python3 benches/roughness.py --synthetic DIR [--scenes S1,S2,..]
(DIR from `d3former synth indoor --config configs/synth/indoor-v1.json --out DIR`; needs
`pip install numpy open3d`.)
"""
import argparse
import os

import numpy as np
import open3d as o3d

REAL = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "real", "3dmatch-redkitchen-0-6")


def voxelise(p, v):
    keys = np.floor(p / v).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.ravel()
    out = np.zeros((inv.max() + 1, 3))
    np.add.at(out, inv, p)
    return out / np.bincount(inv)[:, None]


def normals(p, radius, kmax=24):
    """Per point: the signed normal and the surface variation."""
    tree = o3d.geometry.KDTreeFlann(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)))
    n, var = np.zeros((len(p), 3)), np.zeros(len(p))
    for i, x in enumerate(p):
        _, idx, _ = tree.search_hybrid_vector_3d(x, radius, kmax)
        off = p[list(idx)] - x
        dist = np.linalg.norm(off, axis=1)
        if dist.max() <= 0:
            n[i] = (0, 0, 1)
            continue
        w = dist.max() * 1.01 - dist
        ev, vec = np.linalg.eigh((off * w[:, None]).T @ off)
        z = vec[:, 0]
        n[i] = -z if ((off @ z) * w).sum() < 0 else z
        var[i] = ev[0] / max(ev.sum(), 1e-12)
    return n, var


def roughness(p, v=0.05, r=0.125):
    _, var = normals(voxelise(p, v), r)
    return (f"median {np.median(var):.4f} (p25 {np.percentile(var, 25):.4f}, p75 "
            f"{np.percentile(var, 75):.4f}), flat {np.mean(var < 0.01):.2f}")


def agreement(src, tgt, t):
    row = []
    for v, r in [(0.05, 0.125), (0.1, 0.25)]:
        s, q = voxelise(src, v), voxelise(tgt, v)
        s_t = s @ t[:3, :3].T + t[:3, 3]
        tree = o3d.geometry.KDTreeFlann(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(q)))
        j = np.array([tree.search_knn_vector_3d(x, 1)[1][0] for x in s_t])
        ok = np.linalg.norm(q[j] - s_t, axis=1) < v / 2
        ns, _ = normals(s, r)
        nt, _ = normals(q, r)
        dot = np.einsum("ij,ij->i", ns[ok] @ t[:3, :3].T, nt[j[ok]])
        c = np.cos(np.radians(30))
        row.append(f"{v} m: {ok.sum()} matched, signed {np.mean(dot > c):.2f}, lines {np.mean(abs(dot) > c):.2f}")
    return "; ".join(row)


def read_ply(path):
    return np.asarray(o3d.io.read_point_cloud(path).points)


def synthetic_pairs(root, scene, count=2):
    """The first `count` pairs (i, j), j > i + 1, of a scene's gt.log: (i, j, T_i_j, overlap)."""
    lines = open(os.path.join(root, scene, "gt.log")).read().split("\n")
    overlap = {}
    for line in open(os.path.join(root, scene, "gt_overlap.log")):
        a = line.replace(",", " ").split()
        if a:
            overlap[(int(a[0]), int(a[1]))] = float(a[-1])
    out, k = [], 0
    while k + 4 < len(lines) and len(out) < count:
        head = lines[k].split()
        if len(head) < 3:
            k += 1
            continue
        i, j = int(head[0]), int(head[1])
        t = np.array([[float(x) for x in lines[k + m].split()] for m in range(1, 5)])
        k += 5
        if j > i + 1:
            out.append((i, j, t, overlap.get((i, j), float("nan"))))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--synthetic", required=True, help="the generator's output folder")
    ap.add_argument("--scenes", default="", help="comma-separated; default: the first 3 of splits/val.txt")
    args = ap.parse_args()
    root = os.path.join(args.synthetic, "3dmatch")
    scenes = [s for s in args.scenes.split(",") if s] or open(
        os.path.join(args.synthetic, "splits", "val.txt")).read().split()[:3]
    src = np.load(os.path.join(REAL, "source_cloud_bin_6.npy")).astype(np.float64)
    tgt = np.load(os.path.join(REAL, "target_cloud_bin_0.npy")).astype(np.float64)
    t = np.loadtxt(os.path.join(REAL, "T_target_source.txt"))
    print(f"real source: {roughness(src)}\nreal target: {roughness(tgt)}")
    print(f"real pair 0-6 normals: {agreement(src, tgt, t)}", flush=True)
    rng = np.random.default_rng(0)
    for scene in scenes:
        for i, j, t, ov in synthetic_pairs(root, scene):
            a = read_ply(os.path.join(root, scene, f"cloud_bin_{j}.ply"))
            b = read_ply(os.path.join(root, scene, f"cloud_bin_{i}.ply"))
            print(f"{scene} {i}-{j} (overlap {ov:.2f}): source {roughness(a)}")
            print(f"  normals: {agreement(a, b, t)}")
            noisy = [f"{s * 100:g} cm: {roughness(a + rng.normal(0, s, a.shape))}" for s in (0.005, 0.01)]
            print("  with N(0, s^2) noise: " + " | ".join(noisy), flush=True)


if __name__ == "__main__":
    main()
