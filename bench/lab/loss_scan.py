#!/usr/bin/python3
"""Consecutive-view photometric error vs a scale factor on the exact translations.  loss_scan.py SYNTH_DIR"""
import os, sys; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from lab import *
torch.set_num_threads(1)
for H,W in [(32,104),(64,208)]:
    s = Seq(sys.argv[1], '00', H, W)
    rep_o = dict(self_weight=0.0, multi_view=False, view_weights="paper", photometric="l1", ssim_alpha=0.85, min_depth=1e-3)
    ws = s.windows(10)[::20]
    out = []
    for f in [0.5,0.7,0.85,0.95,1.0,1.05,1.15,1.3,1.5]:
        tot = 0
        for w in ws:
            T = s.T[w]; rel = [np.eye(4)] + [np.linalg.inv(T[i-1]) @ T[i] for i in range(1,len(w))]
            P = torch.tensor(np.stack(rel), dtype=torch.float32).unsqueeze(0).clone(); P[:, :, :3, 3] *= f
            gts = s.depth[w].unsqueeze(0); xi = torch.where(gts>0, 1/gts.clamp_min(1e-3), torch.full_like(gts,0.005))
            l,_,ph = train_ref.multi_view_reprojection(s.images[w].unsqueeze(0), xi, P, torch.from_numpy(s.K).unsqueeze(0), rep_o)
            tot += ph.item()
        out.append((f, round(tot/len(ws),4)))
    print(H, W, out)
