#!/usr/bin/python3
"""Python torch (eager) version of one rdvo training step, for `rdvo bench train --python`.

The nets come from bench/model_ref.py (same modules and parameter names as model/); the losses are
written here from the description in train/losses.h and geometry/*.h (inverse warp through composite
poses, L1 or SSIM photometric error, the mask regulariser, forward-backward flow consistency with the
pseudo-inverse flow, edge-aware smoothness, supervised inverse-depth L1 + gradient similarity), and
the step is: zero_grad, forward of S_fw and S_bw as one batch of 2B, pose vectors -> P_{t->t-1}
(Euler), all loss terms, backward, Adam.

  train_ref.py --config-json CFG --loss-json LOSS --weights W.pt --input IN.pt --threads N
               [--iters I] [--warmup W] [--profile K] [--precision fp32|bf16]

W.pt is rdvo's export (model/export.h) of the very weights the C++ side times, IN.pt holds
{"images" [B,T,3,H,W], "K" [B,3,3], optionally "depth" [B,T,1,H,W]}; the first (untimed) step's loss
terms are printed so that the caller can check that both sides compute the same losses. Prints one
JSON line {"step_ms" (fastest of --iters), "median_step_ms", "ms_per_frame", "terms", "peak_rss_mb", ...} last.
"""
import argparse
import json
import os
import sys
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import model_ref  # noqa: E402

IN_BOUNDS_TOL = 1e-3


# ---------------------------------------------------------------- geometry (geometry/*.cc)
def invert_k(K):
    fx, s, cx = K[..., 0, 0], K[..., 0, 1], K[..., 0, 2]
    fy, cy = K[..., 1, 1], K[..., 1, 2]
    zero, one = torch.zeros_like(fx), torch.ones_like(fx)
    fxfy = fx * fy
    return torch.stack([1.0 / fx, -s / fxfy, (s * cy - cx * fy) / fxfy, zero, 1.0 / fy, -cy / fy,
                        zero, zero, one], -1).view(K.shape)


def pixel_grid(h, w, like):
    v = torch.arange(h, dtype=like.dtype).view(h, 1).expand(h, w)
    u = torch.arange(w, dtype=like.dtype).view(1, w).expand(h, w)
    return torch.stack([u, v, torch.ones(h, w, dtype=like.dtype)], 0)


def backproject(depth, K_inv):
    B, _, H, W = depth.shape
    rays = torch.matmul(K_inv, pixel_grid(H, W, depth).view(1, 3, H * W))
    return rays.view(B, 3, H, W) * depth


def transform_points(T, pts):
    B, _, H, W = pts.shape
    return (torch.matmul(T[:, :3, :3], pts.reshape(B, 3, H * W)) + T[:, :3, 3:4]).view(B, 3, H, W)


def project(pts, K, min_depth):
    B, _, H, W = pts.shape
    p = torch.matmul(K, pts.reshape(B, 3, H * W)).view(B, 3, H, W)
    in_front = pts[:, 2:3] > min_depth
    pixels = p[:, 0:2] / p[:, 2:3].clamp_min(min_depth)
    return pixels, in_front


def sample_bilinear(src, pixels):
    Hs, Ws = src.shape[2], src.shape[3]
    x = pixels[:, 0] * (2.0 / (Ws - 1)) - 1.0
    y = pixels[:, 1] * (2.0 / (Hs - 1)) - 1.0
    return F.grid_sample(src, torch.stack([x, y], -1), mode="bilinear", padding_mode="zeros", align_corners=True)


def in_bounds(pixels, Hs, Ws, tol=IN_BOUNDS_TOL):
    u, v = pixels[:, 0:1], pixels[:, 1:2]
    return (u >= -tol) & (u <= Ws - 1 + tol) & (v >= -tol) & (v <= Hs - 1 + tol)


def inverse_warp(src, depth_tgt, T_src_tgt, K, min_depth):
    H, W = depth_tgt.shape[2], depth_tgt.shape[3]
    pts = transform_points(T_src_tgt, backproject(depth_tgt, invert_k(K)))
    pixels, in_front = project(pts, K, min_depth)
    warped = sample_bilinear(src, pixels)
    mask = (in_bounds(pixels, src.shape[2], src.shape[3]) & in_front).to(src.dtype)
    flow = pixels - pixel_grid(H, W, depth_tgt)[0:2].unsqueeze(0)
    return warped, mask, flow


def rigid_flow(depth_a, T_b_a, K, min_depth):
    H, W = depth_a.shape[2], depth_a.shape[3]
    pixels, _ = project(transform_points(T_b_a, backproject(depth_a, invert_k(K))), K, min_depth)
    return pixels - pixel_grid(H, W, depth_a)[0:2].unsqueeze(0)


def pseudo_inverse(flow_b_to_a, depth_a, T_b_a, K, min_depth):
    warped, mask, _ = inverse_warp(-flow_b_to_a, depth_a, T_b_a, K, min_depth)
    return warped, mask


def flow_consistency_error(flow_a_to_b, pseudo):
    return (flow_a_to_b - pseudo[0]).abs().sum(1, keepdim=True) * pseudo[1]


def se3_identity(batch_shape, like):
    return torch.eye(4, dtype=like.dtype).expand(*batch_shape, 4, 4).clone()


def se3_from_rt(R, t):
    top = torch.cat([R, t.unsqueeze(-1)], -1)
    bottom = torch.zeros(*top.shape[:-2], 1, 4, dtype=R.dtype)
    bottom[..., 3] = 1.0
    return torch.cat([top, bottom], -2)


def se3_inverse(T):
    R_t = T[..., :3, :3].transpose(-1, -2)
    return se3_from_rt(R_t, -torch.matmul(R_t, T[..., :3, 3].unsqueeze(-1)).squeeze(-1))


def single_axis_rotation(a, axis):
    c, s = torch.cos(a), torch.sin(a)
    one, zero = torch.ones_like(a), torch.zeros_like(a)
    e = {0: [one, zero, zero, zero, c, -s, zero, s, c],
         1: [c, zero, s, zero, one, zero, -s, zero, c],
         2: [c, -s, zero, s, c, zero, zero, zero, one]}[axis]
    return torch.stack(e, -1).view(*a.shape, 3, 3)


def pose_vec_to_matrix(v, rotation):
    if rotation != "euler":
        raise SystemExit("train_ref.py: only the Euler rotation parameterisation is implemented, got " + rotation)
    r = v[..., 3:6]
    R = torch.matmul(torch.matmul(single_axis_rotation(r[..., 0], 0), single_axis_rotation(r[..., 1], 1)),
                     single_axis_rotation(r[..., 2], 2))
    return se3_from_rt(R, v[..., 0:3])


def composite_poses(P_rel):
    B, N = P_rel.shape[0], P_rel.shape[1]
    chain = [se3_identity((B,), P_rel)]
    for t in range(1, N):
        chain.append(torch.matmul(chain[-1], P_rel[:, t]))
    C = torch.stack(chain, 1)
    out = torch.matmul(se3_inverse(C).unsqueeze(1), C.unsqueeze(2))
    diag = torch.eye(N, dtype=torch.bool).view(1, N, N, 1, 1)
    return torch.where(diag, torch.eye(4, dtype=P_rel.dtype).view(1, 1, 1, 4, 4), out)


def view_weight(delta, scheme, self_weight):
    if delta == 0:
        return self_weight
    return 1.0 / (2.0 ** delta - 1.0) if scheme == "paper" else 1.0 / (10.0 * 2.0 ** (delta - 1))


def l1_error(a, b):
    return (a - b).abs().mean(1, keepdim=True)


def ssim(a, b):
    C1, C2 = 0.01 ** 2, 0.03 ** 2
    x, y = F.pad(a, (1, 1, 1, 1), mode="reflect"), F.pad(b, (1, 1, 1, 1), mode="reflect")
    pool = lambda z: F.avg_pool2d(z, 3, stride=1)  # noqa: E731
    mu_x, mu_y = pool(x), pool(y)
    sigma_x = pool(x * x) - mu_x * mu_x
    sigma_y = pool(y * y) - mu_y * mu_y
    sigma_xy = pool(x * y) - mu_x * mu_y
    return ((2.0 * mu_x * mu_y + C1) * (2.0 * sigma_xy + C2)) / \
        ((mu_x * mu_x + mu_y * mu_y + C1) * (sigma_x + sigma_y + C2))


def photometric_map(a, b, kind, alpha):
    if kind == "l1":
        return l1_error(a, b)
    l1 = l1_error(a, b)
    if alpha == 0.0:
        return l1
    return alpha * ((1.0 - ssim(a, b)) * 0.5).clamp(0.0, 1.0).mean(1, keepdim=True) + (1.0 - alpha) * l1


def edge_aware_smoothness(xi, img):
    gx = lambda z: z[..., 1:] - z[..., :-1]  # noqa: E731
    gy = lambda z: z[..., 1:, :] - z[..., :-1, :]  # noqa: E731
    wx = torch.exp(-gx(img).abs().mean(1, keepdim=True))
    wy = torch.exp(-gy(img).abs().mean(1, keepdim=True))
    return (gx(xi).abs() * wx).mean() + (gy(xi).abs() * wy).mean()


# ---------------------------------------------------------------- losses (train/losses.cc)
def per_sample_mean(x):
    return x.reshape(x.shape[0], -1).mean(1)


def per_sample_masked_mean(x, m):
    return (x * m).reshape(x.shape[0], -1).sum(1) / m.reshape(m.shape[0], -1).sum(1).clamp_min(1.0)


def tile(x, pairs):
    return x.repeat(pairs, *([1] * (x.dim() - 1)))


def multi_view_reprojection(images, xi, P_rel, K, o):
    B, N, _, H, W = images.shape
    comp = composite_poses(P_rel)
    tgt, src, weight, cons = [], [], [], []
    for t in range(N):
        for i in range(t + 1):
            d = t - i
            if d == 0 and o["self_weight"] <= 0.0:
                continue
            if d > 1 and not o["multi_view"]:
                continue
            tgt.append(t)
            src.append(i)
            weight.append(view_weight(d, o["view_weights"], o["self_weight"]))
            cons.append(d == 1)
    P = len(tgt)
    ti, si = torch.tensor(tgt), torch.tensor(src)
    I_tgt = images.index_select(1, ti).transpose(0, 1).reshape(P * B, 3, H, W)
    I_src = images.index_select(1, si).transpose(0, 1).reshape(P * B, 3, H, W)
    Z_tgt = (1.0 / xi.index_select(1, ti)).transpose(0, 1).reshape(P * B, 1, H, W)
    T = comp[:, ti, si].transpose(0, 1).reshape(P * B, 4, 4)
    warped, mask, _ = inverse_warp(I_src, Z_tgt, T, tile(K, P), o["min_depth"])
    rho = photometric_map(I_tgt, warped, o["photometric"], o["ssim_alpha"])
    omega = mask.to(rho.dtype)
    w = torch.tensor(weight, dtype=rho.dtype).reshape(P, 1)
    loss = (w * per_sample_mean(omega * rho).reshape(P, B)).sum(0).mean()
    mask_reg = (w * per_sample_mean(1.0 - omega).reshape(P, B)).sum(0).mean()
    with torch.no_grad():
        ci = torch.tensor([p for p in range(P) if cons[p]], dtype=torch.long)
        if ci.numel() == 0:
            photometric = torch.zeros(())
        else:
            r = rho.detach().reshape(P, B, 1, H, W).index_select(0, ci).reshape(-1, 1, H, W)
            m = omega.detach().reshape(P, B, 1, H, W).index_select(0, ci).reshape(-1, 1, H, W)
            photometric = per_sample_masked_mean(r, m).mean()
    return loss, mask_reg, photometric


def flow_consistency(xi_fw, P_fw, xi_bw, P_bw, K, min_depth):
    B, N, _, H, W = xi_fw.shape
    P = N - 1
    ti = torch.tensor(list(range(1, N)))
    si = torch.tensor([N - t for t in range(1, N)])

    def stack(x, idx, tail):
        return x.index_select(1, idx).transpose(0, 1).reshape(P * B, *tail)

    Z_t = 1.0 / stack(xi_fw, ti, (1, H, W))
    T_t1_t = stack(P_fw, ti, (4, 4))
    Z_t1 = 1.0 / stack(xi_bw, si, (1, H, W))
    T_t_t1 = stack(P_bw, si, (4, 4))
    KK = tile(K, P)
    F_t_t1 = rigid_flow(Z_t, T_t1_t, KK, min_depth)
    F_t1_t = rigid_flow(Z_t1, T_t_t1, KK, min_depth)
    pseudo_t = pseudo_inverse(F_t1_t, Z_t, T_t1_t, KK, min_depth)
    pseudo_t1 = pseudo_inverse(F_t_t1, Z_t1, T_t_t1, KK, min_depth)
    e1 = per_sample_mean(flow_consistency_error(F_t_t1, pseudo_t)).reshape(P, B)
    e2 = per_sample_mean(flow_consistency_error(F_t1_t, pseudo_t1)).reshape(P, B)
    return 0.5 * (e1 + e2).mean(0).mean()


def gt_inverse(xi, gt):
    gt = gt.to(xi.dtype)
    return torch.where(gt > 0, 1.0 / gt.clamp_min(1e-6), torch.zeros_like(gt)), (gt > 0).to(xi.dtype)


def inverse_depth_l1(xi, gt):
    inv_gt, valid = gt_inverse(xi, gt)
    return per_sample_masked_mean((xi - inv_gt).abs(), valid).mean()


def gradient_similarity(xi, gt, spacings):
    inv_gt, valid = gt_inverse(xi, gt)
    H, W = xi.shape[3], xi.shape[4]
    total, terms = torch.zeros(()), 0
    for h in spacings:
        for axis in (4, 3):
            n = W if axis == 4 else H
            if h >= n:
                continue
            diff = lambda x: x.narrow(axis, h, n - h) - x.narrow(axis, 0, n - h)  # noqa: E731
            m = valid.narrow(axis, h, n - h) * valid.narrow(axis, 0, n - h)
            total = total + per_sample_masked_mean((diff(xi) - diff(inv_gt)).abs(), m).mean()
            terms += 1
    return total / terms


def compute_losses(images_fw, xi_fw, P_fw, xi_bw, P_bw, K, gt, o):
    rep_o, w = o["reprojection"], o["weights"]
    images2 = torch.cat([images_fw, images_fw.flip(1)], 0)
    xi2 = torch.cat([xi_fw, xi_bw], 0)
    loss, mask_reg, photometric = multi_view_reprojection(images2, xi2, torch.cat([P_fw, P_bw], 0),
                                                          torch.cat([K, K], 0), rep_o)
    terms = {"reprojection": 2.0 * loss, "mask_reg": 2.0 * mask_reg, "photometric": photometric}
    total = w["reprojection"] * terms["reprojection"] + w["mask_reg"] * terms["mask_reg"]
    if w["fb_consistency"] > 0:
        terms["fb_consistency"] = flow_consistency(xi_fw, P_fw, xi_bw, P_bw, K, rep_o["min_depth"])
        total = total + w["fb_consistency"] * terms["fb_consistency"]
    if o["supervised"]:
        gt2 = torch.cat([gt, gt.flip(1)], 0)
        terms["depth_l1"] = inverse_depth_l1(xi2, gt2)
        total = total + w["depth_l1"] * terms["depth_l1"]
        if w["grad_similarity"] > 0:
            terms["grad_similarity"] = gradient_similarity(xi2, gt2, o["grad_similarity_spacings"])
            total = total + w["grad_similarity"] * terms["grad_similarity"]
    elif w["smoothness"] > 0:
        terms["smoothness"] = edge_aware_smoothness(xi2.reshape(-1, 1, *xi2.shape[3:]),
                                                    images2.reshape(-1, 3, *images2.shape[3:]))
        total = total + w["smoothness"] * terms["smoothness"]
    terms["total"] = total
    return total, {k: float(v) for k, v in terms.items()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config-json", required=True)
    ap.add_argument("--loss-json", required=True)
    ap.add_argument("--weights", required=True)
    ap.add_argument("--input", required=True)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--profile", type=int, default=0, help="print the top-K ops of one step (autograd profiler)")
    ap.add_argument("--precision", choices=["fp32", "bf16"], default="fp32",
                    help="bf16: torch.cpu.amp.autocast(bfloat16) around each net call and each sequence, as rdvo "
                         "--precision bf16 (bench/model_ref.py PRECISION); losses and geometry in float32")
    a = ap.parse_args()
    model_ref.PRECISION = a.precision
    with open(a.config_json) as f:
        cfg = dict(model_ref.DEFAULTS)
        cfg.update(json.load(f))
    with open(a.loss_json) as f:
        lo = json.load(f)
    torch.set_num_threads(a.threads)
    model_ref.reset_peak_rss()
    depth, pose = model_ref.DepthNet(cfg), model_ref.PoseNet(cfg)
    d = torch.load(a.weights)
    depth.load_state_dict({k[6:]: v for k, v in d.items() if k.startswith("depth.")}, strict=True)
    pose.load_state_dict({k[5:]: v for k, v in d.items() if k.startswith("pose.")}, strict=True)
    inp = torch.load(a.input)
    images, K, gt = inp["images"], inp["K"], inp.get("depth")
    B, T = images.shape[0], images.shape[1]
    depth.train()
    pose.train()
    params = list(depth.parameters()) + list(pose.parameters())
    opt = torch.optim.Adam(params, lr=lo["lr"], betas=(lo["beta1"], lo["beta2"]), eps=lo["adam_eps"])

    def step():
        opt.zero_grad(set_to_none=True)
        xi, pv = model_ref.run_sequence(depth, pose, torch.cat([images, images.flip(1)], 0))
        P = pose_vec_to_matrix(pv, cfg["rotation"])
        total, terms = compute_losses(images, xi[:B], P[:B], xi[B:], P[B:], K, gt, lo)
        total.backward()
        opt.step()
        return terms

    first_terms = step()  # the first step is part of the warm-up; its terms are the check values
    for _ in range(a.warmup - 1):
        step()
    times = []
    for _ in range(a.iters):
        t0 = time.perf_counter()
        step()
        times.append((time.perf_counter() - t0) * 1e3)
    times.sort()
    step_ms, median_ms = times[0], times[len(times) // 2]
    rss = model_ref.peak_rss_mb()
    if a.profile > 0:
        with torch.autograd.profiler.profile() as prof:
            step()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=a.profile))
    print(json.dumps(dict(config=cfg["name"], threads=a.threads, batch=B, frames=T, step_ms=step_ms,
                          median_step_ms=median_ms, ms_per_frame=step_ms / (B * T), terms=first_terms, peak_rss_mb=rss,
                          precision=a.precision, torch=torch.__version__)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
