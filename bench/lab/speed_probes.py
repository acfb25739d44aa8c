#!/usr/bin/python3
"""Two probes of where a paper-config training step could still get faster, on bench/model_ref.py's nets
(Python eager, 2 threads; BENCHMARKS.md, issue 16, lab notebook 15). Run with rdvo's allocator settings
(GLIBC_TUNABLES, model/runtime.h) so that page faults do not dominate:

  layer-major   the nets over a T-frame window frame by frame (as rdvo and train_ref.py run them) vs
                layer by layer: every non-recurrent convolution, norm and activation of all T frames as one
                batch, only the ConvLSTMs' h-half of the gate convolution per frame (per-frame BatchNorm
                statistics through an [N, T*C, H, W] view). Forward + backward of a dummy loss.
  norm-cost     what the ConvNormAct epilogue (cast to float32, train-mode BatchNorm, LeakyReLU, cast back)
                costs over one T-frame step: every ConvNormAct output shape of both nets at 128x416, batch 2,
                forward + backward, fp32 and bf16 inputs.

  speed_probes.py layer-major [--frames 10]
  speed_probes.py norm-cost [--frames 10]
"""
import argparse
import os
import sys
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import model_ref as m  # noqa: E402


def timed(fn, reps):
    fn()
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def layer_major(frames, reps):
    cfg = dict(m.DEFAULTS)
    d, p = m.DepthNet(cfg), m.PoseNet(cfg)
    d.train()
    p.train()
    N, T, H, W = 2, frames, cfg["height"], cfg["width"]

    def cna(mod, x):  # x [N*T, C, H, W], sample-major: frame t of sample n at n*T + t
        y = mod.conv(x)
        c, h, w = y.shape[1:]
        bn = mod.norm
        y = F.batch_norm(y.view(N, T * c, h, w), None, None, bn.weight.repeat(T), bn.bias.repeat(T), True, 0.0,
                         bn.eps).view(N * T, c, h, w)
        return F.leaky_relu(y, cfg["leaky_slope"]) if mod.act == "leaky" else F.relu(y)

    def lstm(cell, x):
        n, cx, k = cell.hidden, x.shape[1], cell.conv.weight.shape[-1]
        wt = cell.conv.weight
        gx = F.conv2d(x, wt[:, :cx], cell.conv.bias, padding=k // 2).view(N, T, 4 * n, *x.shape[2:])
        wh = wt[:, cx:].contiguous()
        h = c = None
        hs = []
        for t in range(T):
            g = gx[:, t] if h is None else gx[:, t] + F.conv2d(h, wh, None, padding=k // 2)
            sig, gg = torch.sigmoid(g[:, :3 * n]), torch.tanh(g[:, 3 * n:])
            c = sig[:, :n] * gg if c is None else torch.addcmul(sig[:, n:2 * n] * c, sig[:, :n], gg)
            h = sig[:, 2 * n:3 * n] * torch.tanh(c)
            hs.append(h)
        return torch.stack(hs, 1).view(N * T, n, *x.shape[2:])

    def depth_lm(img):
        skips, x = [], img
        for l in range(7):
            x = lstm(getattr(d, "enc%d_lstm" % l), cna(getattr(d, "enc%d" % l), x))
            skips.append(x)
        for j in range(6):
            s = skips[5 - j]
            up = m.crop_or_pad(cna(getattr(d, "dec%d_up" % j), x), s.shape[2], s.shape[3])
            x = cna(getattr(d, "dec%d" % j), torch.cat([up, s], 1))
        up = m.crop_or_pad(cna(d.out_up, x), H, W)
        return torch.sigmoid(d.out_conv(up)) * cfg["inv_depth_scale"] + cfg["inv_depth_min"]

    def pose_lm(img, xi):
        x = torch.cat([img, xi], 1)
        for l in range(7):
            x = lstm(getattr(p, "enc%d_lstm" % l), cna(getattr(p, "enc%d" % l), x))
        return p.out_conv(x).mean(dim=(2, 3)) * cfg["pose_scale"]

    images = torch.rand(N, T, 3, H, W)

    def per_frame():
        xi, pv = m.run_sequence(d, p, images)
        (xi.mean() + pv.sum()).backward()

    def by_layer():
        flat = images.reshape(N * T, 3, H, W)
        xi = depth_lm(flat)
        (xi.mean() + pose_lm(flat, xi).sum()).backward()

    for _ in range(2):  # alternating, since the machine's speed drifts
        a, b = timed(per_frame, reps), timed(by_layer, reps)
        print("frame by frame %.0f ms, layer by layer %.0f ms (%.2fx)" % (a * 1e3, b * 1e3, a / b))


def norm_cost(frames, reps):
    H, W = 128, 416

    def size(level):
        return -(-H // 2 ** level), -(-W // 2 ** level)

    enc, dec = m.DEFAULTS["depth_enc_channels"], m.DEFAULTS["depth_dec_channels"]
    shapes = [(c,) + size(l + 1) for l, c in enumerate(enc)]  # depth encoder
    for j, c in enumerate(dec):
        shapes += [(c,) + size(6 - j)] * 2  # decoder: deconv + conv
    shapes.append((m.DEFAULTS["depth_out_channels"], H, W))
    shapes += [(c,) + size(l + 1) for l, c in enumerate(m.DEFAULTS["pose_conv_channels"])]  # pose encoder
    for dtype in (torch.float32, torch.bfloat16):
        total = 0.0
        for (c, h, w) in shapes:
            y = torch.randn(2, c, h, w, dtype=dtype, requires_grad=True)
            bn = torch.nn.BatchNorm2d(c, eps=1e-3, momentum=0.01)

            def one():
                z = F.leaky_relu(bn(y.float()), 0.2).to(dtype)
                z.backward(torch.ones_like(z))

            total += timed(one, reps)
        print("%s: cast + BatchNorm + LeakyReLU (+ cast back), %d shapes, fwd + bwd: %.0f ms per %d-frame step"
              % (str(dtype).replace("torch.", ""), len(shapes), total * frames * 1e3, frames))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("probe", choices=["layer-major", "norm-cost"])
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    (layer_major if a.probe == "layer-major" else norm_cost)(a.frames, a.reps)


if __name__ == "__main__":
    main()
