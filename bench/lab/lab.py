#!/usr/bin/python3
"""Shared helpers of the issue-13 lab experiments (BENCHMARKS.md, "Learning"): rdvo synth folders read
at a network resolution (INTER_AREA images, K by the pixel-centre rule, depth by the sparse min-resize of
preprocess/), 0.3 m keyframes, 10-frame windows, and Eigen depth metrics. The nets and losses are
bench/model_ref.py and bench/train_ref.py (Python transcriptions of rdvo's)."""
import argparse, glob, json, math, os, sys, time
import numpy as np, cv2, torch, torch.nn.functional as F
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import model_ref, train_ref

def common_args(lr):
    """The arguments depth_only.py and pose_only.py share (data, split, config, schedule, batch, seed)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="rdvo synth folder with the training sequences")
    ap.add_argument("--train", default="00,01"); ap.add_argument("--test", default="02")
    ap.add_argument("--test-data", default="")
    ap.add_argument("--config", default="tiny"); ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--eval-every", type=int, default=200); ap.add_argument("--lr", type=float, default=lr)
    ap.add_argument("--batch", type=int, default=2); ap.add_argument("--seq-len", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1); ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--tag", default=""); ap.add_argument("--sched", default="")
    ap.add_argument("--norm", default=""); ap.add_argument("--lstm-levels", default="")
    return ap

def read_poses(p):
    a = np.loadtxt(p).reshape(-1, 3, 4)
    T = np.tile(np.eye(4), (a.shape[0], 1, 1)); T[:, :3, :] = a; return T

def read_K(calib):
    for line in open(calib):
        if line.startswith("P2:") or line.startswith("P0:"):
            v = np.array([float(x) for x in line.split()[1:]]).reshape(3, 4); return v[:, :3]

def scale_K(K, w, h, nw, nh):
    sx, sy = nw / w, nh / h; K = K.copy()
    K[0, 0] *= sx; K[1, 1] *= sy; K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5; K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K

def sparse_min_resize(d, nw, nh):
    h, w = d.shape; out = np.zeros((nh, nw), np.float32)
    rows = np.clip(np.rint((np.arange(h) + 0.5) * nh / h - 0.5).astype(int), 0, nh - 1)
    cols = np.clip(np.rint((np.arange(w) + 0.5) * nw / w - 0.5).astype(int), 0, nw - 1)
    big = np.where(d > 0, d, np.inf).astype(np.float32)
    acc = np.full((nh, nw), np.inf, np.float32)
    np.minimum.at(acc, (rows[:, None].repeat(w, 1), cols[None, :].repeat(h, 0)), big)
    out[np.isfinite(acc)] = acc[np.isfinite(acc)]; return out

class Seq:
    def __init__(self, root, name, H, W):
        imgs = sorted(glob.glob(f"{root}/sequences/{name}/image_2/*.png"))
        deps = sorted(glob.glob(f"{root}/sequences/{name}/depth/*.png"))
        self.T = read_poses(f"{root}/poses/{name}.txt")
        K0 = read_K(f"{root}/sequences/{name}/calib.txt")
        im0 = cv2.imread(imgs[0]); h, w = im0.shape[:2]
        self.K = scale_K(K0, w, h, W, H).astype(np.float32)
        I, D, Dfull = [], [], []
        for a, b in zip(imgs, deps):
            rgb = cv2.cvtColor(cv2.imread(a), cv2.COLOR_BGR2RGB)
            I.append(cv2.resize(rgb, (W, H), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.)
            dz = cv2.imread(b, cv2.IMREAD_ANYDEPTH).astype(np.float32) / 256.
            Dfull.append(dz); D.append(sparse_min_resize(dz, W, H))
        self.images = torch.from_numpy(np.stack(I)).permute(0, 3, 1, 2).contiguous()
        self.depth = torch.from_numpy(np.stack(D)).unsqueeze(1)
        self.depth_full = np.stack(Dfull)
        # keyframes >= 0.3 m
        keep = [0]
        for i in range(1, len(self.T)):
            if np.linalg.norm(self.T[i][:3, 3] - self.T[keep[-1]][:3, 3]) >= 0.3: keep.append(i)
        self.keys = keep

    def windows(self, n=10):
        return [self.keys[i:i + n] for i in range(len(self.keys) - n + 1)]

def depth_metrics(pred, gt, median=False, max_depth=80.0):
    m = (gt > 1e-3) & (gt < max_depth)
    g, p = gt[m].astype(np.float64), pred[m].astype(np.float64)
    if median: p = p * np.median(g) / np.median(p)
    p = np.clip(p, 1e-3, max_depth)
    th = np.maximum(g / p, p / g)
    return dict(abs_rel=np.mean(np.abs(g - p) / g), a1=np.mean(th < 1.25), rmse=np.sqrt(np.mean((g - p) ** 2)))

def eval_depth(depth, pose, seq, median=False, reset_every=0, every=1):
    depth.eval(); pose.eval()
    res = []
    with torch.no_grad():
        ds = ps = None
        Hf, Wf = seq.depth_full.shape[1:]
        for t in range(len(seq.images)):
            if reset_every and t % reset_every == 0: ds = ps = None
            xi, ds = depth(seq.images[t:t + 1], ds)
            _, ps = pose(seq.images[t:t + 1], xi, ps)
            if t % every: continue
            z = (1.0 / xi)[0, 0].numpy()
            zf = cv2.resize(z, (Wf, Hf), interpolation=cv2.INTER_LINEAR)
            res.append(depth_metrics(zf, seq.depth_full[t], median))
    depth.train(); pose.train()
    return {k: float(np.mean([r[k] for r in res])) for k in res[0]}
