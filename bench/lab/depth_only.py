#!/usr/bin/python3
"""Depth net alone, supervised by the exact depth: --loss invl1 (the paper) | logl1, --init-depth (output
bias), --lr/--sched, --lstm-levels (encoder levels that keep their ConvLSTM). Prints held-out AbsRel.
  depth_only.py --data SYNTH --train 00,01 --test 02 [--test-data SYNTH2] --loss logl1 --init-depth 10
"""
import argparse, json, math, os, random, sys, time
import numpy as np, torch
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from lab import *

ap = common_args(lr=2e-3)
ap.add_argument("--loss", default="invl1"); ap.add_argument("--gs", type=float, default=0.0)
ap.add_argument("--inv-scale", type=float, default=10.0)
ap.add_argument("--inv-min", type=float, default=0.01); ap.add_argument("--fwbw", type=int, default=1)
ap.add_argument("--init-depth", type=float, default=0)
a = ap.parse_args()
torch.set_num_threads(a.threads); torch.manual_seed(a.seed); random.seed(a.seed)
cfgs = {"tiny": dict(name="tiny", width_mult=0.25, height=32, width=104, norm="group", norm_groups=4),
        "small": dict(name="small", width_mult=0.5, height=64, width=208, norm="group")}
cfg = dict(model_ref.DEFAULTS); cfg.update(cfgs[a.config])
if a.norm: cfg["norm"] = a.norm
cfg["inv_depth_scale"] = a.inv_scale; cfg["inv_depth_min"] = a.inv_min
H, W = cfg["height"], cfg["width"]
tr = [Seq(a.data, s, H, W) for s in a.train.split(",")]
te = [Seq(a.test_data or a.data, s, H, W) for s in a.test.split(",")]
wins = [(s, w) for s in tr for w in s.windows(a.seq_len)]
print(f"{len(wins)} windows", flush=True)
depth, pose = model_ref.DepthNet(cfg), model_ref.PoseNet(cfg)
if a.init_depth > 0:
    import math
    sg = (1.0 / a.init_depth - a.inv_min) / a.inv_scale
    with torch.no_grad(): depth.out_conv.bias.fill_(math.log(sg / (1 - sg)))
opt = torch.optim.Adam(depth.parameters(), lr=a.lr)
def lr_at(step):
    if a.sched == "cos": return a.lr * 0.5 * (1 + math.cos(math.pi * step / a.steps))
    if a.sched == "wcos":
        w = min(1.0, step / 50.0); return a.lr * w * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * step / a.steps)))
    return a.lr

def loss_fn(xi, gt):
    inv_gt, valid = train_ref.gt_inverse(xi, gt)
    if a.loss == "invl1":
        l = train_ref.per_sample_masked_mean((xi - inv_gt).abs(), valid).mean()
    elif a.loss == "logl1":
        lg = torch.log(gt.clamp_min(1e-3))
        l = train_ref.per_sample_masked_mean((-torch.log(xi) - lg).abs(), valid).mean()
    if a.gs > 0: l = l + a.gs * train_ref.gradient_similarity(xi, gt, [1, 2, 4, 8])
    return l

def depth_fwd(frame, state):
    skips, nxt = [], []
    x = frame
    for l in range(7):
        y = getattr(depth, "enc%d" % l)(x)
        if a.lstm_levels and str(l) not in a.lstm_levels.split(","):
            x = y; nxt.append(None)
        else:
            x, s_ = getattr(depth, "enc%d_lstm" % l)(y, None if state is None else state[l]); nxt.append(s_)
        skips.append(x)
    for j in range(6):
        skip = skips[5 - j]
        up = model_ref.crop_or_pad(getattr(depth, "dec%d_up" % j)(x), skip.shape[2], skip.shape[3])
        x = getattr(depth, "dec%d" % j)(torch.cat([up, skip], 1))
    up = model_ref.crop_or_pad(depth.out_up(x), frame.shape[2], frame.shape[3])
    return torch.sigmoid(depth.out_conv(up)) * cfg["inv_depth_scale"] + cfg["inv_depth_min"], nxt
if a.lstm_levels:
    depth.forward = depth_fwd

def run(images):
    ds = None; out = []
    for t in range(images.shape[1]):
        xi, ds = depth(images[:, t], ds); out.append(xi)
    return torch.stack(out, 1)

t0 = time.time(); hist = []
for step in range(1, a.steps + 1):
    batch = random.sample(wins, a.batch)
    imgs = torch.stack([s.images[w] for s, w in batch]); gts = torch.stack([s.depth[w] for s, w in batch])
    if a.fwbw:
        imgs = torch.cat([imgs, imgs.flip(1)]); gts = torch.cat([gts, gts.flip(1)])
    for g in opt.param_groups: g["lr"] = lr_at(step)
    xi = run(imgs); l = loss_fn(xi, gts)
    opt.zero_grad(); l.backward(); opt.step()
    if step % 50 == 0: print(f"step {step} loss {l.item():.4f} {time.time()-t0:.0f}s", flush=True)
    if step % a.eval_every == 0 or step == a.steps:
        mtr = eval_depth(depth, pose, tr[0], every=4); mte = eval_depth(depth, pose, te[0], every=2)
        print(f"EVAL {a.tag} step {step} t {time.time()-t0:.0f}s train absrel {mtr['abs_rel']:.4f} a1 {mtr['a1']:.3f} | test absrel {mte['abs_rel']:.4f} a1 {mte['a1']:.3f}", flush=True)
