#!/usr/bin/env python3
"""Independent NumPy reference for rdvo's depth metrics (Eigen protocol, as monodepth2 computes them).

Used by eval/depth_metrics_test.cc to check eval/depth_metrics.cc on random inputs. Reads *.npy depth maps
(float, metres, 0 = missing) matched by file stem from --pred and --gt, prints JSON:
{"metrics": {...mean over images...}, "images": [{"name", "metrics", "scale_ratio", "valid_pixels"}],
 "ratio": {"mean", "std", "median"}}.
"""
import argparse
import json
import os
import sys

import numpy as np

CROPS = {
    "garg": (0.40810811, 0.99189189, 0.03594771, 0.96405229),
    "eigen": (0.3324324, 0.91351351, 0.0359477, 0.96405229),
}


def resize_linear(img, out_h, out_w):
    """Bilinear resize with half-pixel centres and edge clamping (what cv2.INTER_LINEAR does)."""
    in_h, in_w = img.shape

    def axis(n_out, n_in):
        x = (np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5
        x0 = np.floor(x).astype(np.int64)
        a = x - x0
        a[x0 < 0] = 0.0
        x0[x0 < 0] = 0
        hi = x0 >= n_in - 1
        x0[hi] = n_in - 1
        a[hi] = 0.0
        x1 = np.minimum(x0 + 1, n_in - 1)
        return x0, x1, a

    r0, r1, ar = axis(out_h, in_h)
    c0, c1, ac = axis(out_w, in_w)
    img = img.astype(np.float64)
    top = img[r0][:, c0] * (1 - ac) + img[r0][:, c1] * ac
    bot = img[r1][:, c0] * (1 - ac) + img[r1][:, c1] * ac
    return top * (1 - ar)[:, None] + bot * ar[:, None]


def errors(gt, pred):
    thresh = np.maximum(gt / pred, pred / gt)
    a1 = (thresh < 1.25).mean()
    a2 = (thresh < 1.25 ** 2).mean()
    a3 = (thresh < 1.25 ** 3).mean()
    rmse = np.sqrt(((gt - pred) ** 2).mean())
    rmse_log = np.sqrt(((np.log(gt) - np.log(pred)) ** 2).mean())
    abs_rel = np.mean(np.abs(gt - pred) / gt)
    sq_rel = np.mean(((gt - pred) ** 2) / gt)
    return dict(abs_rel=abs_rel, sq_rel=sq_rel, rmse=rmse, rmse_log=rmse_log, a1=a1, a2=a2, a3=a3)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pred", required=True)
    ap.add_argument("--gt", required=True)
    ap.add_argument("--crop", default="garg", choices=["garg", "eigen", "none"])
    ap.add_argument("--min-depth", type=float, default=1e-3)
    ap.add_argument("--max-depth", type=float, default=80.0)
    ap.add_argument("--median-scaling", action="store_true")
    args = ap.parse_args()

    names = sorted(os.path.splitext(f)[0] for f in os.listdir(args.gt) if f.endswith(".npy"))
    if not names:
        sys.exit("no .npy files in " + args.gt)
    images, ratios = [], []
    for name in names:
        gt = np.load(os.path.join(args.gt, name + ".npy")).astype(np.float64)
        pred = np.load(os.path.join(args.pred, name + ".npy")).astype(np.float64)
        h, w = gt.shape
        if pred.shape != gt.shape:
            pred = resize_linear(pred, h, w).astype(np.float32).astype(np.float64)
        mask = (gt > args.min_depth) & (gt < args.max_depth)
        if args.crop != "none":
            r0, r1, c0, c1 = CROPS[args.crop]
            crop = np.array([r0 * h, r1 * h, c0 * w, c1 * w]).astype(np.int32)
            crop_mask = np.zeros(mask.shape, dtype=bool)
            crop_mask[crop[0]:crop[1], crop[2]:crop[3]] = True
            mask &= crop_mask
        g = gt[mask]
        p = pred[mask]
        ratio = 1.0
        if args.median_scaling:
            ratio = np.median(g) / np.median(p)
            p = p * ratio
        ratios.append(ratio)
        p = np.clip(p, args.min_depth, args.max_depth)
        images.append(dict(name=name, metrics=errors(g, p), scale_ratio=ratio, valid_pixels=int(mask.sum())))
    keys = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]
    mean = {k: float(np.mean([im["metrics"][k] for im in images])) for k in keys}
    for im in images:
        im["metrics"] = {k: float(v) for k, v in im["metrics"].items()}
        im["scale_ratio"] = float(im["scale_ratio"])
    ratios = np.array(ratios)
    print(json.dumps(dict(metrics=mean, images=images,
                          ratio=dict(mean=float(ratios.mean()), std=float(ratios.std()),
                                     median=float(np.median(ratios))))))


if __name__ == "__main__":
    main()
