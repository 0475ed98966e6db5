"""How often the local reference frame of a point agrees between two real scans of the same
surface: the real 3DMatch pair under its GT, at the indoor-small backbone's first two levels.

The frame is the one of `common/src/geometry/local_frame.rs` (distance-weighted covariance
about the point over its <= 24 nearest neighbours within the KPConv radius; x = largest,
z = smallest eigenvector, each signed towards the weighted offsets), re-implemented here in
numpy so the check runs without a build. Usage: python3 benches/lrf_agreement.py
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
    print(f"voxel {v} radius {r}: {n} matched points; frame angle median {np.median(ang):.1f} deg, <15 deg {np.mean(ang<15):.2f}, <30 deg {np.mean(ang<30):.2f}; x sign flipped {xflip/n:.2f}, z sign flipped {zflip/n:.2f}")
