#!/usr/bin/python3
"""Python torch (eager) version of rdvo's DepthNet + PoseNet (model/*.h), written independently from
the C++ code from the same description, with the same parameter names, so that

  * `rdvo bench model --python` can time the same networks on the same machine, and
  * model/export_test.cc can load rdvo's exported weights here and compare the outputs.

Modes:
  bench:  model_ref.py --config-json CFG --threads N --frames T [--iters I] [--warmup W] [--precision bf16]
          prints one JSON line {"forward_ms_per_frame", "fwbw_ms_per_frame", "peak_rss_mb", params...}
  check:  model_ref.py --config-json CFG --check-weights W.pt --check-input IN.pt --check-output OUT.pt
          loads rdvo's export, runs the sequence in IN["images"] in eval mode, saves inv_depth/pose_vec.
"""
import argparse
import json
import math
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

DEFAULTS = dict(
    name="paper", height=128, width=416, width_mult=1.0, rotation="euler", norm="batch", norm_groups=8,
    bn_momentum=0.01, norm_eps=1e-3, leaky_slope=0.2, lstm_kernel=3, forget_bias=1.0,
    depth_enc_channels=[32, 64, 128, 256, 256, 256, 512], depth_dec_channels=[256, 128, 128, 128, 64, 32],
    depth_out_channels=16, inv_depth_scale=10.0, inv_depth_min=0.01,
    pose_conv_channels=[32, 64, 128, 256, 256, 256, 512], pose_lstm_channels=[32, 64, 128, 256, 256, 256, 512],
    pose_kernels=[3] * 7, pose_scale=0.01, bn_scale=True, tf_same_padding=False, depth_head="rdvo")


# "bf16": the nets run as rdvo's --precision bf16 does (model/precision.h), with torch.cpu.amp.autocast
# (bfloat16) around each net call and around each run_sequence (the weight-cast cache); the norms, the
# ConvLSTM gates and state and the output heads in float32.
PRECISION = "fp32"


def autocast():
    return torch.cpu.amp.autocast(enabled=PRECISION == "bf16", dtype=torch.bfloat16)


def f32(x):
    """x in float32; x itself when it already is (so that fp32 graphs, e.g. the ONNX export's, get no Cast)."""
    return x if x.dtype == torch.float32 else x.float()


def zero_pad(x, pads):
    """F.pad(x, pads) with zeros (pads in F.pad's order). model/onnx_export.py swaps in a Concat-based
    version, since OpenCV 4.6's ONNX importer cannot read the Pad node torch 1.13 exports for it."""
    return F.pad(x, pads)


def scaled(cfg, c):
    return max(1, int(math.floor(c * cfg["width_mult"] + 0.5)))  # round half away from zero, like lround


class ConvNormAct(nn.Module):
    def __init__(self, cfg, cin, cout, k, stride, transposed, act):
        super().__init__()
        bias = cfg["norm"] == "none"
        if transposed:
            self.conv = nn.ConvTranspose2d(cin, cout, k, stride=2, padding=k // 2, output_padding=1, bias=bias)
        else:
            self.conv = nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=bias)
        if cfg["norm"] == "batch":
            self.norm = nn.BatchNorm2d(cout, eps=cfg["norm_eps"], momentum=cfg["bn_momentum"])
            if not cfg["bn_scale"]:
                self.norm.register_parameter("weight", None)  # beta only (slim batch_norm scale=False)
        elif cfg["norm"] == "group":
            self.norm = nn.GroupNorm(math.gcd(cfg["norm_groups"], cout), cout, eps=cfg["norm_eps"])
        else:
            self.norm = None
        self.act = act
        self.slope = cfg["leaky_slope"]
        self.tf_same = cfg["tf_same_padding"] and stride > 1
        self.transposed = transposed
        self.k = k
        self.stride = stride

    def tf_same_conv(self, x):
        if self.transposed:
            # TF SAME deconv n -> 2n: adjoint of the SAME stride-2 conv on 2n, whose padding before is
            # (k - 2) // 2: the unpadded transposed conv ((n-1)*2 + k rows) from row (k - 2) // 2 on.
            y = F.conv_transpose2d(x, self.conv.weight, self.conv.bias, stride=2)
            p = (self.k - 2) // 2
            return y[:, :, p:p + 2 * x.shape[2], p:p + 2 * x.shape[3]]
        pads = []
        for n in (x.shape[3], x.shape[2]):  # F.pad order: last dimension first
            out = -(-n // self.stride)
            total = max((out - 1) * self.stride + self.k - n, 0)
            pads += [total // 2, total - total // 2]
        return F.conv2d(zero_pad(x, pads), self.conv.weight, self.conv.bias, stride=self.stride)

    def forward(self, x):
        y = self.tf_same_conv(x) if self.tf_same else self.conv(x)
        if self.norm is not None:
            y = self.norm(f32(y))
        if self.act == "leaky":
            y = F.leaky_relu_(y, self.slope)
        elif self.act == "relu":
            y = F.relu_(y)
        return y


class ConvLSTMCell(nn.Module):
    def __init__(self, cin, hidden, k, forget_bias):
        super().__init__()
        self.hidden = hidden
        self.conv = nn.Conv2d(cin + hidden, 4 * hidden, k, padding=k // 2, bias=True)
        with torch.no_grad():
            self.conv.bias.zero_()
            self.conv.bias[hidden:2 * hidden].fill_(forget_bias)  # gates [i, f, o, g]

    def forward(self, x, state):
        n = self.hidden
        if state is None:
            h = x.new_zeros(x.shape[0], n, x.shape[2], x.shape[3])
            c = h
        else:
            h, c = state
        gates = f32(self.conv(torch.cat([x, h], 1)))
        sig = torch.sigmoid(gates[:, :3 * n])
        g = torch.tanh(gates[:, 3 * n:])
        c2 = torch.addcmul(sig[:, n:2 * n] * c, sig[:, :n], g)
        h2 = sig[:, 2 * n:3 * n] * torch.tanh(c2)
        return h2, (h2, c2)


def crop_or_pad(x, h, w):
    x = x[:, :, :h, :w]
    if x.shape[2] < h or x.shape[3] < w:
        x = zero_pad(x, (0, w - x.shape[3], 0, h - x.shape[2]))
    return x


class DepthNet(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        k = cfg["lstm_kernel"]
        enc = []
        cin = 3
        for l in range(7):
            ch = scaled(cfg, cfg["depth_enc_channels"][l])
            enc.append(ch)
            setattr(self, "enc%d" % l, ConvNormAct(cfg, cin, ch, 3, 2, False, "leaky"))
            setattr(self, "enc%d_lstm" % l, ConvLSTMCell(ch, ch, k, cfg["forget_bias"]))
            cin = ch
        for j in range(6):
            ch = scaled(cfg, cfg["depth_dec_channels"][j])
            setattr(self, "dec%d_up" % j, ConvNormAct(cfg, cin, ch, 3, 2, True, "leaky"))
            setattr(self, "dec%d" % j, ConvNormAct(cfg, ch + enc[5 - j], ch, 3, 1, False, "leaky"))
            cin = ch
        out = scaled(cfg, cfg["depth_out_channels"])
        self.out_up = ConvNormAct(cfg, cin, out, 3, 2, True, "leaky")
        if cfg["depth_head"] == "official":  # upcnv1 -> icnv1 (3x3) -> disp1 (1x1)
            self.out_dec = ConvNormAct(cfg, out, out, 3, 1, False, "leaky")
            self.out_conv = nn.Conv2d(out, 1, 1)
        else:
            self.out_dec = None
            self.out_conv = nn.Conv2d(out, 1, 3, padding=1)

    def forward(self, frame, state):
        with autocast():
            return self.forward_fp(frame, state)

    def forward_fp(self, frame, state):
        skips, nxt = [], []
        x = frame
        for l in range(7):
            y = getattr(self, "enc%d" % l)(x)
            x, s = getattr(self, "enc%d_lstm" % l)(y, None if state is None else state[l])
            nxt.append(s)
            skips.append(x)
        for j in range(6):
            skip = skips[5 - j]
            up = crop_or_pad(getattr(self, "dec%d_up" % j)(x), skip.shape[2], skip.shape[3])
            x = getattr(self, "dec%d" % j)(torch.cat([up, skip], 1))
        up = crop_or_pad(self.out_up(x), frame.shape[2], frame.shape[3])
        if self.out_dec is not None:
            up = self.out_dec(up)
        with torch.cpu.amp.autocast(enabled=False):
            xi = torch.sigmoid(self.out_conv(f32(up))) * self.cfg["inv_depth_scale"] + self.cfg["inv_depth_min"]
        return xi, nxt


class PoseNet(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        cin = 4
        for l in range(7):
            conv_ch = scaled(cfg, cfg["pose_conv_channels"][l])
            lstm_ch = scaled(cfg, cfg["pose_lstm_channels"][l])
            setattr(self, "enc%d" % l, ConvNormAct(cfg, cin, conv_ch, cfg["pose_kernels"][l], 2, False, "relu"))
            setattr(self, "enc%d_lstm" % l, ConvLSTMCell(conv_ch, lstm_ch, cfg["lstm_kernel"], cfg["forget_bias"]))
            cin = lstm_ch
        self.out_conv = nn.Conv2d(cin, 6, 1)

    def forward(self, frame, inv_depth, state):
        with autocast():
            return self.forward_fp(frame, inv_depth, state)

    def forward_fp(self, frame, inv_depth, state):
        x = torch.cat([frame, inv_depth], 1)
        nxt = []
        for l in range(7):
            y = getattr(self, "enc%d" % l)(x)
            x, s = getattr(self, "enc%d_lstm" % l)(y, None if state is None else state[l])
            nxt.append(s)
        with torch.cpu.amp.autocast(enabled=False):
            raw = self.out_conv(f32(x)).mean(dim=(2, 3))
        ts = self.cfg.get("pose_translation_scale", self.cfg["pose_scale"])
        if ts == self.cfg["pose_scale"]:
            return raw * self.cfg["pose_scale"], nxt
        return torch.cat([raw[:, :3] * ts, raw[:, 3:] * self.cfg["pose_scale"]], 1), nxt


def run_sequence(depth, pose, images):
    # bf16: one autocast region around the whole sequence, so the weights are cast once per call (autocast's
    # cache), as rdvo's model::CastCacheScope does; the nets' own regions nest inside it.
    with autocast():
        ds = ps = None
        xis, poses = [], []
        for t in range(images.shape[1]):
            frame = images[:, t]
            xi, ds = depth(frame, ds)
            p, ps = pose(frame, xi, ps)
            xis.append(xi)
            poses.append(torch.zeros_like(p) if t == 0 else p)  # first frame: identity
        return torch.stack(xis, 1), torch.stack(poses, 1)


def reset_peak_rss():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def peak_rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config-json", required=True)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--check-weights")
    ap.add_argument("--check-input")
    ap.add_argument("--check-output")
    ap.add_argument("--precision", choices=["fp32", "bf16"], default="fp32")
    a = ap.parse_args()
    global PRECISION
    PRECISION = a.precision
    with open(a.config_json) as f:
        user = json.load(f)
    cfg = dict(DEFAULTS)
    cfg.update(user)
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    depth, pose = DepthNet(cfg), PoseNet(cfg)

    if a.check_weights:
        d = torch.load(a.check_weights)
        depth.load_state_dict({k[6:]: v for k, v in d.items() if k.startswith("depth.")}, strict=True)
        pose.load_state_dict({k[5:]: v for k, v in d.items() if k.startswith("pose.")}, strict=True)
        depth.eval()
        pose.eval()
        images = torch.load(a.check_input)["images"]
        with torch.no_grad():
            xi, pv = run_sequence(depth, pose, images)
        torch.save({"inv_depth": xi, "pose_vec": pv}, a.check_output)
        return 0

    reset_peak_rss()
    H, W, T = cfg["height"], cfg["width"], a.frames
    images = torch.rand(1, T, 3, H, W)
    # Forward: eval mode, no autograd, batch 1.
    depth.eval()
    pose.eval()
    with torch.no_grad():
        for _ in range(a.warmup):
            run_sequence(depth, pose, images)
        t0 = time.perf_counter()
        for _ in range(a.iters):
            run_sequence(depth, pose, images)
        fwd = (time.perf_counter() - t0) * 1e3 / (a.iters * T)
    # Forward + backward: train mode, forward and reversed sequence as one batch of 2.
    depth.train()
    pose.train()

    def step():
        xi, pv = run_sequence(depth, pose, torch.cat([images, images.flip(1)], 0))
        loss = xi.mean() + pv.abs().mean()
        depth.zero_grad(set_to_none=True)
        pose.zero_grad(set_to_none=True)
        loss.backward()

    for _ in range(a.warmup):
        step()
    t0 = time.perf_counter()
    for _ in range(a.iters):
        step()
    fwbw = (time.perf_counter() - t0) * 1e3 / (a.iters * T)
    print(json.dumps(dict(
        config=cfg["name"], height=H, width=W, frames=T, threads=a.threads, forward_ms_per_frame=fwd,
        fwbw_ms_per_frame=fwbw, peak_rss_mb=peak_rss_mb(),
        params_depth=sum(p.numel() for p in depth.parameters()),
        params_pose=sum(p.numel() for p in pose.parameters()), torch=torch.__version__)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
