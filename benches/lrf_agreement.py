"""How often the local reference frame of a point agrees between two real scans of the same
surface: the real 3DMatch pair under its GT, at the indoor-small backbone's first two levels.

The frame is the one of `common/src/geometry/local_frame.rs` (distance-weighted covariance
about the point over its <= 24 nearest neighbours within the KPConv radius; x = largest,
z = smallest eigenvector, each signed towards the weighted offsets), re-implemented here in
numpy so the check runs without a build; and the normal alone (z), which is all that
`kernel_frame = "cylindrical"` takes from the frame. Usage: python3 benches/lrf_agreement.py
"""
import numpy as np
import os
d=os.path.join(os.path.dirname(__file__), '..', '..', 'shared', 'data', 'real', '3dmatch-redkitchen-0-6') + '/'
S=np.load(d+'source_cloud_bin_6.npy'); T=np.load(d+'target_cloud_bin_0.npy')
G=np.loadtxt(d+'T_target_source.txt')
def vox(p,v):
    k=np.floor(p/v).astype(np.int64); _,inv=np.unique(k,axis=0,return_inverse=True)
    inv=inv.ravel(); n=inv.max()+1
    out=np.zeros((n,3)); np.add.at(out,inv,p); c=np.bincount(inv,minlength=n)
    return out/c[:,None]
def frames(p,r,kmax=24):
    F=np.zeros((len(p),3,3))
    for i in range(len(p)):
        dd=np.linalg.norm(p-p[i],axis=1); idx=np.where(dd<r)[0]
        idx=idx[np.argsort(dd[idx])][:kmax]
        off=p[idx]-p[i]; dist=np.linalg.norm(off,axis=1); reach=dist.max()
        if reach<=0: F[i]=np.eye(3); continue
        w=reach*1.01-dist
        C=(off*w[:,None]).T@off
        ev,V=np.linalg.eigh(C)
        def sg(a):
            s=((off@a)*w).sum(); return -a if s<0 else a
        x=sg(V[:,2]); z=sg(V[:,0]); y=np.cross(z,x)
        F[i]=np.stack([x,y,z])
    return F
for v,r in [(0.05,0.125),(0.1,0.25)]:
    s=vox(S,v); t=vox(T,v)
    s_t=s@G[:3,:3].T+G[:3,3]
    # correspondences: nearest target voxel within v/2
    D=np.linalg.norm(s_t[:,None,:]-t[None,:,:],axis=2); j=D.argmin(1); ok=D[np.arange(len(s)),j]<v*0.5
    Fs=frames(s,r); Ft=frames(t,r)
    R=G[:3,:3]
    ang=[];xflip=0;zflip=0
    for i in np.where(ok)[0]:
        A=Fs[i]@R.T   # source frame axes expressed in the target frame
        B=Ft[j[i]]
        M=B@A.T
        a=np.degrees(np.arccos(np.clip((np.trace(M)-1)/2,-1,1))); ang.append(a)
        xflip+= (A[0]@B[0])<0; zflip+=(A[2]@B[2])<0
    ang=np.array(ang); n=len(ang)
    # The normal alone, as kernel_frame = "cylindrical" uses it: as a line and with its sign.
    zz=np.array([(Fs[i]@R.T)[2]@Ft[j[i]][2] for i in np.where(ok)[0]])
    c30=np.cos(np.radians(30))
    print(f"voxel {v} radius {r}: normals within 30 deg {np.mean(zz>c30):.2f} signed, {np.mean(abs(zz)>c30):.2f} as lines")
    print(f"voxel {v} radius {r}: {n} matched points; frame angle median {np.median(ang):.1f} deg, <15 deg {np.mean(ang<15):.2f}, <30 deg {np.mean(ang<30):.2f}; x sign flipped {xflip/n:.2f}, z sign flipped {zflip/n:.2f}")

# How far the frames carry: a hand-made descriptor of each point's neighbourhood, binned in
# the coordinates each kernel frame gives the offsets, and how often a source point's nearest
# target descriptor lies within two voxels of its true correspondence (under the GT). The
# neighbourhood is the next level's (2r), as the deeper KPConv layers see it.
def descriptors(p, F, r, mode, bins=4, kmax=48):
    out = np.zeros((len(p), bins ** 3 if mode == "full" else bins * bins))
    for i in range(len(p)):
        dd = np.linalg.norm(p - p[i], axis=1); idx = np.where((dd < r) & (dd > 0))[0]
        idx = idx[np.argsort(dd[idx])][:kmax]
        if len(idx) == 0: continue
        loc = (p[idx] - p[i]) @ F[i].T
        if mode == "full":
            q = np.clip(((loc / r + 1) / 2 * bins).astype(int), 0, bins - 1)
            np.add.at(out[i], q[:, 0] * bins * bins + q[:, 1] * bins + q[:, 2], 1)
        else:
            h = loc[:, 2] if mode == "cyl" else np.abs(loc[:, 2])
            rho = np.sqrt(np.maximum((loc ** 2).sum(1) - h ** 2, 0))
            a = np.clip((rho / r * bins).astype(int), 0, bins - 1)
            lo = -1 if mode == "cyl" else 0
            b = np.clip(((h / r - lo) / (1 - lo) * bins).astype(int), 0, bins - 1)
            np.add.at(out[i], a * bins + b, 1)
        out[i] /= np.linalg.norm(out[i]) + 1e-9
    return out
for v, r in [(0.05, 0.125), (0.1, 0.25)]:
    s = vox(S, v); t = vox(T, v)
    s_t = s @ G[:3, :3].T + G[:3, 3]
    D = np.linalg.norm(s_t[:, None, :] - t[None, :, :], axis=2); j = D.argmin(1)
    ok = np.where(D[np.arange(len(s)), j] < v * 0.5)[0]
    Fs = frames(s, r); Ft = frames(t, r)
    row = []
    for mode, label in [("full", "full frame"), ("cyl", "cylindrical, signed h"), ("abs", "cylindrical, |h|")]:
        ds = descriptors(s, Fs, 2 * r, mode); dt = descriptors(t, Ft, 2 * r, mode)
        nn = np.argmax(ds[ok] @ dt.T, axis=1)
        hit = np.linalg.norm(t[nn] - t[j[ok]], axis=1) < 2 * v
        row.append(f"{label} {hit.mean():.3f}")
    print(f"voxel {v}: nearest descriptor within 2 voxels of the truth ({len(ok)} points): " + ", ".join(row))
