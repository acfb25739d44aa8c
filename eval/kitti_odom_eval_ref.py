#!/usr/bin/python3
"""Independent NumPy reference of kitti-odom-eval (Huangying Zhan, kitti_odometry.py) for rdvo's tests.

Written from the tool's published definitions (no internet here, nothing copied); odom_ref_test runs it on
KITTI ground truth and perturbed copies and checks that `rdvo eval-odom` agrees to 4 significant digits.

What kitti-odom-eval does, step by step (and this script too):
  1. Poses: 12 numbers per line (3x4 of T_world_cam), or 13 with a leading frame index; keyed by frame
     (the line number when there is no index).
  2. Both trajectories are re-expressed relative to the prediction's first frame idx0:
     P[i] <- inv(P[idx0]) P[i], G[i] <- inv(G[idx0]) G[i] for the frames i of the prediction.
  3. Alignment on the positions of the prediction's frames:
       scale : s = sum(g . p) / sum(p . p), translations of P multiplied by s;
       6dof  : Umeyama R, t (no scale), P <- [R t] P;
       7dof  : Umeyama s, R, t; translations scaled by s, then P <- [R t] P.
       (scale_7dof, which only applies the Umeyama scale, has no rdvo counterpart and is not offered.)
  4. Trajectory distances along the GT (all GT frames, sorted by key), segment lengths 100..800 m, a
     first frame every 10 frames; last frame = first i >= first with dist[i] > dist[first] + length;
     a segment counts when both end frames are in the prediction. E = inv(inv(P_f) P_l) (inv(G_f) G_l);
     t_err = |t(E)| / length, r_err = acos(clamp((tr R(E) - 1) / 2, -1, 1)) / length; the sequence's
     errors are the means over all its segments (t_err * 100 in %, r_err * 180/pi * 100 in deg/100 m).
     Per-length errors are the means over the segments of each length.
  5. ATE = sqrt(mean |t(G_i) - t(P_i)|^2) over the prediction's frames (after alignment).
  6. RPE over consecutive prediction frames i, i+1: E = inv(inv(G_i) G_{i+1}) (inv(P_i) P_{i+1});
     mean |t(E)| (m) and mean rotation angle (deg).

Differences between kitti-odom-eval and the KITTI devkit's C++ (evaluate_odometry.cpp):
  - The devkit reads exactly 12 numbers per line and needs a pose for every GT frame; it neither re-bases
    to the first frame (it assumes frame 0 is identity, as in KITTI's GT) nor aligns (it evaluates metric
    stereo/LiDAR results), and it has no ATE/RPE. kitti-odom-eval adds frame indices, re-basing,
    scale/6dof/7dof alignment, ATE and RPE. The segment errors (step 10, lengths 100..800, last-frame
    search, E, t_err and r_err per metre) are identical, and so are the results for a full-length
    prediction whose first pose is identity when no alignment is used.
  - Averages over several sequences: the devkit pools all segments of all sequences into one mean;
    kitti-odom-eval reports each sequence's mean (and averages those). rdvo reports per sequence.
  - Re-basing in kitti-odom-eval applies to GT frames present in the prediction only; when a frame-indexed
    prediction skips frames and does not start at an identity GT frame, the GT distances mix re-based and
    raw poses. This script (like rdvo) re-bases every GT frame, which equals the tool whenever the
    prediction's first GT pose is identity (KITTI frame 0) or the prediction has every frame.
  - kitti-odom-eval's RPE indexes frame i+1 for every prediction frame i and fails (KeyError) on a
    prediction that skips frames; this script (like rdvo) uses only pairs i, i+1 that both exist.
  - The devkit's r_err clamps with float literals (1.0f) and computes in double otherwise; no numeric
    effect at 4 significant digits.

Usage: kitti_odom_eval_ref.py --gt FILE --pred FILE [--align none|scale|6dof|7dof]   (JSON on stdout)
"""
import argparse
import json
import sys

import numpy as np

LENGTHS = [100, 200, 300, 400, 500, 600, 700, 800]
STEP = 10


def load_poses(path):
    poses = {}
    with open(path) as f:
        for n, line in enumerate(f):
            vals = [float(v) for v in line.split()]
            if not vals:
                continue
            if len(vals) not in (12, 13):
                raise SystemExit("%s:%d: expected 12 or 13 numbers, got %d" % (path, n + 1, len(vals)))
            T = np.eye(4)
            T[:3, :4] = np.asarray(vals[-12:]).reshape(3, 4)
            poses[int(vals[0]) if len(vals) == 13 else n] = T
    return poses


def umeyama(x, y, with_scale):
    """x, y: 3 x n. Returns R, t, c minimising |y - (c R x + t)|^2."""
    n = x.shape[1]
    mx, my = x.mean(axis=1), y.mean(axis=1)
    xc, yc = x - mx[:, None], y - my[:, None]
    var_x = np.sum(xc * xc) / n
    cov = yc @ xc.T / n
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    c = np.trace(np.diag(D) @ S) / var_x if with_scale else 1.0
    t = my - c * (R @ mx)
    return R, t, c


def rot_err(E):
    return np.arccos(max(min(0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0), 1.0), -1.0))


def evaluate(gt, pred, align):
    keys = sorted(pred.keys())
    for k in keys:
        if k not in gt:
            raise SystemExit("predicted frame %d is not in the ground truth" % k)
    k0 = keys[0]
    p0_inv, g0_inv = np.linalg.inv(pred[k0]), np.linalg.inv(gt[k0])
    P = {k: p0_inv @ pred[k] for k in keys}
    G = {k: g0_inv @ gt[k] for k in sorted(gt.keys())}

    xyz_p = np.array([P[k][:3, 3] for k in keys]).T
    xyz_g = np.array([G[k][:3, 3] for k in keys]).T
    scale = 1.0
    if align == "scale":
        scale = np.sum(xyz_g * xyz_p) / np.sum(xyz_p * xyz_p)
        for k in keys:
            P[k][:3, 3] *= scale
    elif align in ("6dof", "7dof"):
        R, t, scale = umeyama(xyz_p, xyz_g, align == "7dof")
        A = np.eye(4)
        A[:3, :3], A[:3, 3] = R, t
        for k in keys:
            P[k][:3, 3] *= scale
            P[k] = A @ P[k]

    gkeys = sorted(G.keys())
    pos = np.array([G[k][:3, 3] for k in gkeys])
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    segs = []  # (first, length, t_err, r_err)
    for fi in range(0, len(gkeys), STEP):
        for L in LENGTHS:
            # First index >= fi with dist > dist[fi] + L: dist is non-decreasing and every index < fi has
            # dist <= dist[fi] < dist[fi] + L, so searchsorted(side="right") equals the tool's linear scan.
            li = int(np.searchsorted(dist, dist[fi] + L, side="right"))
            if li >= len(gkeys):
                continue
            f, l = gkeys[fi], gkeys[li]
            if f not in P or l not in P:
                continue
            dg = np.linalg.inv(G[f]) @ G[l]
            dp = np.linalg.inv(P[f]) @ P[l]
            E = np.linalg.inv(dp) @ dg
            segs.append((f, L, np.linalg.norm(E[:3, 3]) / L, rot_err(E) / L))

    out = {"align": align, "scale": float(scale), "num_segments": len(segs), "num_matched_frames": len(keys)}
    if segs:
        out["t_err_percent"] = float(np.mean([s[2] for s in segs]) * 100)
        out["r_err_deg_per_100m"] = float(np.mean([s[3] for s in segs]) * 180 / np.pi * 100)
    else:
        out["t_err_percent"] = out["r_err_deg_per_100m"] = 0.0
    out["per_length"] = []
    for L in LENGTHS:
        sl = [s for s in segs if s[1] == L]
        out["per_length"].append({
            "length": L, "num_segments": len(sl),
            "t_err_percent": float(np.mean([s[2] for s in sl]) * 100) if sl else 0.0,
            "r_err_deg_per_100m": float(np.mean([s[3] for s in sl]) * 180 / np.pi * 100) if sl else 0.0})
    err = np.array([G[k][:3, 3] - P[k][:3, 3] for k in keys])
    out["ate_m"] = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
    rt, rr = [], []
    for k in keys:
        if k + 1 not in P:
            continue
        E = np.linalg.inv(np.linalg.inv(G[k]) @ G[k + 1]) @ (np.linalg.inv(P[k]) @ P[k + 1])
        rt.append(np.linalg.norm(E[:3, 3]))
        rr.append(rot_err(E))
    out["num_rpe_pairs"] = len(rt)
    out["rpe_trans_m"] = float(np.mean(rt)) if rt else 0.0
    out["rpe_rot_deg"] = float(np.mean(rr) * 180 / np.pi) if rr else 0.0
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gt", required=True)
    ap.add_argument("--pred", required=True)
    ap.add_argument("--align", default="none", choices=["none", "scale", "6dof", "7dof"])
    a = ap.parse_args()
    gt, pred = load_poses(a.gt), load_poses(a.pred)
    if not gt or not pred:
        raise SystemExit("empty pose file")
    json.dump(evaluate(gt, pred, a.align), sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
