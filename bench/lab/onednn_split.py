#!/usr/bin/python3
"""Where a training step's oneDNN time goes, from ONEDNN_VERBOSE=1 logs (BENCHMARKS.md, issue 16, lab
notebook 15). Each log holds W warm-up steps and one timed step; the last 1/(W+1) of the "exec" lines are
that step (both `rdvo bench train` and bench/train_ref.py run the same ops every step).

  ONEDNN_VERBOSE=1 rdvo bench train --config paper --frames 10 --iters 1 --warmup 1 --precision fp32 \\
      --threads 2 > rdvo.log
  onednn_split.py rdvo.log [python.log ...] [--steps 2]

Prints, per log: the summed primitive time of the step (ms) by kind (convolution forward / backward-data /
backward-weights, reorder), the reorders split into weights (4-d, first dimension > 2, i.e. O x I x kh x kw)
and activations, and the five costliest reorder shapes.
"""
import argparse
import collections


def split(path, steps):
    lines = [l for l in open(path, errors="replace") if l.startswith("onednn_verbose,exec")]
    lines = lines[len(lines) - len(lines) // steps:]
    by_kind, calls = collections.defaultdict(float), collections.Counter()
    reorder = collections.defaultdict(float)
    shapes = collections.defaultdict(float)
    for l in lines:
        f = l.rstrip().split(",")
        kind, prop, shape, ms = f[3], f[5], f[-2], float(f[-1])
        key = kind if kind == "reorder" else "%s %s" % (kind, prop)
        by_kind[key] += ms
        calls[key] += 1
        if kind == "reorder":
            dims = shape.split("x")
            reorder["weights" if len(dims) == 4 and int(dims[0]) > 2 else "activations"] += ms
            shapes[shape] += ms
    return by_kind, calls, reorder, shapes


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("logs", nargs="+")
    ap.add_argument("--steps", type=int, default=2, help="steps in each log (warm-up + timed)")
    a = ap.parse_args()
    for path in a.logs:
        by_kind, calls, reorder, shapes = split(path, a.steps)
        print("%s: oneDNN %.0f ms in the last step" % (path, sum(by_kind.values())))
        for k, v in sorted(by_kind.items(), key=lambda kv: -kv[1]):
            print("  %-32s %8.1f ms %6d calls" % (k, v, calls[k]))
        print("  reorders: weights %.0f ms, activations %.0f ms" % (reorder["weights"], reorder["activations"]))
        for s, v in sorted(shapes.items(), key=lambda kv: -kv[1])[:5]:
            print("    %-20s %7.1f ms" % (s, v))


if __name__ == "__main__":
    main()
