#!/usr/bin/python3
"""Prototype of geometry/direct_align: Gauss-Newton pose refinement with finite-difference Jacobians,
from a constant 0.9 m forward start, with exact, noisy and blurred depth.  gn_proto.py SYNTH_DIR [SEQ]"""
import os, sys, time; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from lab import *
torch.set_num_threads(1)

def se3_exp_small(d):  # d [B,6] = [t, w] -> [B,4,4] (first order + Rodrigues)
    t, w = d[:, :3], d[:, 3:]
    th = w.norm(dim=1, keepdim=True).clamp_min(1e-12)
    k = w / th; Kx = torch.zeros(d.shape[0], 3, 3)
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx = Kx - Kx.transpose(1, 2)
    s, c = torch.sin(th)[..., None], torch.cos(th)[..., None]
    R = torch.eye(3) + s * Kx + (1 - c) * Kx @ Kx
    T = torch.eye(4).repeat(d.shape[0], 1, 1); T[:, :3, :3] = R; T[:, :3, 3] = t
    return T

def residual(I_src, I_tgt, Z, T, K):
    warped, mask, _ = train_ref.inverse_warp(I_src, Z, T, K, 1e-3)
    return (warped - I_tgt) * mask, mask

def refine(I_src, I_tgt, Z, T0, K, iters=10, levels=(4, 2, 1), eps=1e-4, huber=0.05):
    T = T0.clone(); B = T.shape[0]
    for lv in levels:
        if lv > 1:
            Is = F.avg_pool2d(I_src, lv); It = F.avg_pool2d(I_tgt, lv)
            Zs = -F.max_pool2d(-Z, lv)
            Kl = K.clone(); Kl[:, :2] /= lv; Kl[:, 0, 2] = (K[:, 0, 2] + 0.5) / lv - 0.5; Kl[:, 1, 2] = (K[:, 1, 2] + 0.5) / lv - 0.5
        else:
            Is, It, Zs, Kl = I_src, I_tgt, Z, K
        for it in range(iters):
            r0, m0 = residual(Is, It, Zs, T, Kl)
            r0 = r0.reshape(B, -1)
            J = []
            for i in range(6):
                d = torch.zeros(B, 6); d[:, i] = eps
                ri, _ = residual(Is, It, Zs, se3_exp_small(d) @ T, Kl)
                J.append((ri.reshape(B, -1) - r0) / eps)
            J = torch.stack(J, 2)  # [B, N, 6]
            w = torch.where(r0.abs() < huber, torch.ones_like(r0), huber / r0.abs().clamp_min(1e-12))
            Hm = (J * w[..., None]).transpose(1, 2) @ J + 1e-6 * torch.eye(6)
            g = (J * w[..., None]).transpose(1, 2) @ r0[..., None]
            delta = -torch.linalg.solve(Hm, g)[..., 0]
            T = se3_exp_small(delta) @ T
    return T

if __name__ == "__main__":
    s = Seq(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else '00', 32, 104)
    idx = s.keys
    tgt = torch.tensor(idx[1:]); src = torch.tensor(idx[:-1])
    G = torch.tensor(np.stack([np.linalg.inv(s.T[a]) @ s.T[b] for a, b in zip(idx[:-1], idx[1:])]), dtype=torch.float32)
    K = torch.from_numpy(s.K).unsqueeze(0).repeat(len(tgt), 1, 1)
    Zgt = torch.where(s.depth[tgt] > 0, s.depth[tgt], torch.full_like(s.depth[tgt], 200.0))
    for name, Z in [('gt depth', Zgt), ('noisy depth x(1+0.15N)', Zgt * (1 + 0.15 * torch.randn_like(Zgt)).clamp(0.5, 2)), ('blurred depth', F.avg_pool2d(Zgt, 5, 1, 2))]:
        T0 = torch.eye(4).repeat(len(tgt), 1, 1); T0[:, 2, 3] = 0.9  # constant 0.9 m forward init
        t0 = time.time(); T = refine(s.images[src], s.images[tgt], Z, T0, K); dt = time.time() - t0
        te = (T[:, :3, 3] - G[:, :3, 3]).norm(dim=1); tn = G[:, :3, 3].norm(dim=1)
        Rr = T[:, :3, :3].transpose(1, 2) @ G[:, :3, :3]
        ang = torch.rad2deg(torch.acos(((Rr.diagonal(dim1=1, dim2=2).sum(1) - 1) / 2).clamp(-1, 1)))
        Rb = torch.rad2deg(torch.acos(((G[:, :3, :3].diagonal(dim1=1, dim2=2).sum(1) - 1) / 2).clamp(-1, 1)))
        print(f"{name}: t err {te.mean():.4f} m (rel {te.sum()/tn.sum():.3f}), r err {ang.mean():.3f} deg (zero-rot {Rb.mean():.3f}), len ratio {T[:, :3, 3].norm(dim=1).sum()/tn.sum():.3f}, {dt*1000/len(tgt):.1f} ms/pair")
