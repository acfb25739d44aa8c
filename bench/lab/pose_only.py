#!/usr/bin/python3
"""Pose net alone: GT inverse depth as its depth input; loss = consecutive reprojection with GT depth
(--loss photo) or direct supervision with GT relative poses (--loss gt)."""
import argparse, json, math, os, random, sys, time
import numpy as np, torch
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from lab import *

ap = common_args(lr=1e-3)
ap.add_argument("--loss", default="photo")
ap.add_argument("--pose-scale", type=float, default=0.01)
ap.add_argument("--tscale", type=float, default=0); ap.add_argument("--zero-init", type=int, default=0)
ap.add_argument("--pair", type=int, default=0, help="feed I_{t-1} too")
ap.add_argument("--nolstm", type=int, default=0)
ap.add_argument("--residual", type=int, default=0)
ap.add_argument("--nostate", type=int, default=0)
ap.add_argument("--skips", default="1")
ap.add_argument("--coords", type=int, default=0)
ap.add_argument("--multi", type=int, default=0)
ap.add_argument("--photometric", default="l1")
a = ap.parse_args()
torch.set_num_threads(a.threads); torch.manual_seed(a.seed); random.seed(a.seed)
cfgs = {"tiny": dict(name="tiny", width_mult=0.25, height=32, width=104, norm="group", norm_groups=4),
        "small": dict(name="small", width_mult=0.5, height=64, width=208, norm="group")}
cfg = dict(model_ref.DEFAULTS); cfg.update(cfgs[a.config]); cfg["pose_scale"] = 1.0
if a.norm: cfg["norm"] = a.norm
H, W = cfg["height"], cfg["width"]
tr = [Seq(a.data, s, H, W) for s in a.train.split(",")]
te = [Seq(a.test_data or a.data, s, H, W) for s in a.test.split(",")]
skips = [int(k) for k in a.skips.split(",")]
wins = [(s, s.keys[i:i + k * a.seq_len:k]) for s in tr for k in skips for i in range(len(s.keys) - k * (a.seq_len - 1))]
print(len(wins), "windows", flush=True)
pose = model_ref.PoseNet(cfg)
if a.pair:
    import torch.nn as nn
    c0 = pose.enc0.conv; pose.enc0.conv = nn.Conv2d(7 + 2 * a.coords, c0.out_channels, c0.kernel_size, c0.stride, c0.padding, bias=False)
if a.zero_init:
    with torch.no_grad(): pose.out_conv.weight.zero_(); pose.out_conv.bias.zero_()
scale = torch.tensor([a.tscale or a.pose_scale] * 3 + [a.pose_scale] * 3)
opt = torch.optim.Adam(pose.parameters(), lr=a.lr)

def run(images, xi):
    ps = None; out = []
    for t in range(images.shape[1]):
        x = images[:, t]
        if a.pair: x = torch.cat([x, images[:, max(t - 1, 0)]], 1)
        if a.pair or a.nolstm or a.residual or a.lstm_levels: v, ps = pose_fwd(x, xi[:, t], ps)
        else: v, ps = pose(x, xi[:, t], ps)
        v = v * scale
        out.append(torch.zeros_like(v) if t == 0 else v)
    return torch.stack(out, 1)

K_ = torch.from_numpy(tr[0].K)
_v, _u = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
RAYS = torch.stack([(_u - K_[0, 2]) / K_[0, 0], (_v - K_[1, 2]) / K_[1, 1]]).unsqueeze(0)
def pose_fwd(x, xi, state):
    x = torch.cat([x, xi] + ([RAYS.expand(x.shape[0], -1, -1, -1)] if a.coords else []), 1); nxt = []
    for l in range(7):
        y = getattr(pose, "enc%d" % l)(x)
        if a.nolstm or (a.lstm_levels and str(l) not in a.lstm_levels.split(",")): x = y; nxt.append(None); continue
        x, s = getattr(pose, "enc%d_lstm" % l)(y, None if (state is None or a.nostate) else state[l]); nxt.append(s)
        if a.residual: x = x + y
    return pose.out_conv(x).mean(dim=(2, 3)), nxt

def gt_rel(seq, idx):
    T = seq.T[idx]; rel = [np.eye(4)] + [np.linalg.inv(T[i - 1]) @ T[i] for i in range(1, len(idx))]
    return torch.tensor(np.stack(rel), dtype=torch.float32)

def eval_pose(seq, keys=True):
    pose.eval(); errs = []; tn = []; te_ = []; ratios = []
    with torch.no_grad():
        idx = seq.keys if keys else list(range(len(seq.images)))
        xi = torch.where(seq.depth > 0, 1.0 / seq.depth.clamp_min(1e-3), torch.full_like(seq.depth, 0.005)).unsqueeze(0)
        xi = xi[:, idx]
        v = run(seq.images[idx].unsqueeze(0), xi)[0]
        P = train_ref.pose_vec_to_matrix(v, "euler").numpy(); G = gt_rel(seq, idx).numpy()
        for t in range(1, len(idx)):
            e = np.linalg.norm(P[t][:3, 3] - G[t][:3, 3]); errs.append(e); tn.append(np.linalg.norm(G[t][:3, 3]))
            te_.append(np.linalg.norm(P[t][:3, 3]))
            R = P[t][:3, :3].T @ G[t][:3, :3]; ratios.append(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    pose.train()
    return dict(rel_t=float(np.sum(errs) / np.sum(tn)), len_ratio=float(np.sum(te_) / np.sum(tn)), r_deg=float(np.mean(ratios)))

def eval_windows(seq, n=40):
    pose.eval(); rs = []; ts = []; base = []; tp = []; tg = []
    ws = seq.windows(a.seq_len)[::max(1, len(seq.windows(a.seq_len)) // n)]
    with torch.no_grad():
        for w in ws:
            gts = seq.depth[w].unsqueeze(0)
            xi = torch.where(gts > 0, 1.0 / gts.clamp_min(1e-3), torch.full_like(gts, 0.005))
            v = run(seq.images[w].unsqueeze(0), xi)[0]
            P = train_ref.pose_vec_to_matrix(v, "euler").numpy(); G = gt_rel(seq, w).numpy()
            for t in range(1, len(w)):
                R = P[t][:3, :3].T @ G[t][:3, :3]; rs.append(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
                base.append(np.degrees(np.arccos(np.clip((np.trace(G[t][:3, :3]) - 1) / 2, -1, 1))))
                ts.append(np.linalg.norm(P[t][:3, 3] - G[t][:3, 3])); tp.append(np.linalg.norm(P[t][:3, 3])); tg.append(np.linalg.norm(G[t][:3, 3]))
    pose.train()
    return dict(r_deg=round(float(np.mean(rs)),3), r_base=round(float(np.mean(base)),3), t_m=round(float(np.mean(ts)),3), len_ratio=round(float(np.sum(tp)/np.sum(tg)),3), corr=round(float(np.corrcoef(tp,tg)[0,1]),3))

rep_o = dict(self_weight=0.0, multi_view=bool(a.multi), view_weights="paper", photometric=a.photometric, ssim_alpha=0.85, min_depth=1e-3)
t0 = time.time()
for step in range(1, a.steps + 1):
    batch = random.sample(wins, a.batch)
    imgs = torch.stack([s.images[w] for s, w in batch]); gts = torch.stack([s.depth[w] for s, w in batch])
    Ks = torch.stack([torch.from_numpy(s.K) for s, w in batch])
    xi = torch.where(gts > 0, 1.0 / gts.clamp_min(1e-3), torch.full_like(gts, 0.005))
    if a.sched == "cos":
        for g in opt.param_groups: g["lr"] = a.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * step / a.steps)))
    v = run(imgs, xi); P = train_ref.pose_vec_to_matrix(v, "euler")
    if a.loss == "photo":
        l, _, ph = train_ref.multi_view_reprojection(imgs, xi, P, Ks, rep_o)
    else:
        G = torch.stack([gt_rel(s, w) for s, w in batch])
        l = (P[:, 1:, :3, :] - G[:, 1:, :3, :]).abs().mean()
    opt.zero_grad(); l.backward(); opt.step()
    if step % 50 == 0: print(f"step {step} loss {l.item():.4f} {time.time()-t0:.0f}s", flush=True)
    if step % a.eval_every == 0 or step == a.steps:
        mtr = eval_windows(tr[0]); mte = eval_windows(te[0]); mte2 = eval_windows(te[1]) if len(te) > 1 else {}
        print(f"EVAL {a.tag} step {step} t {time.time()-t0:.0f}s train {mtr} | test {mte} | test2 {mte2}", flush=True)
