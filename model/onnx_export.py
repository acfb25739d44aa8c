#!/usr/bin/python3
"""ONNX export of rdvo's nets as single-step graphs; run by `rdvo export --format onnx` (apps/cmd_export.cc).

  onnx_export.py --weights W.pt --spec SPEC.json --out DIR --opset N

W.pt is rdvo's name -> tensor dict (model/export.h). SPEC.json is the step interface rdvo computed from its
own nets (model/interop.h): for "depth" and "pose" the graph file and every input and output with its name
and shape, and the model config. This script builds bench/model_ref.py's nets (the independent Python
version of rdvo's nets, checked against rdvo by model/export_test), loads the weights, wraps each net in a
module that takes and returns the ConvLSTM states as plain tensors, exports it with torch.onnx.export
(eval mode, fixed shapes, the given opset), checks it with onnx.checker and against SPEC's names and
shapes, and writes DIR/<file> (temporary name, then rename). It prints one JSON line: the versions, each
graph's op types and the rewrites made for OpenCV 4.6's importer:

  * zero padding (TF "SAME" convs, model_ref.zero_pad) as Concat with zero constants instead of Pad: torch
    exports F.pad's pads as a computed subgraph (ConstantOfShape, Slice with step -1, Transpose, Cast) that
    its constant folding leaves in place and OpenCV cannot read. Checked here: both versions give
    identical outputs on random inputs.
  * Identity nodes on constants (torch's de-duplication of equal initializers) become initializers, and
    every constant input of a Concat gets its own initializer (OpenCV adds a layer per constant input
    name and refuses a name twice). Both are renamings: the graph computes the same function.
"""
import argparse
import json
import os
import sys
import warnings

import torch

try:
    import onnx
except ImportError:
    sys.exit("onnx_export.py: python module onnx not found (Debian: apt-get install python3-onnx)")

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "bench"))
import model_ref  # noqa: E402

F_PAD = model_ref.zero_pad  # F.pad


def concat_zero_pad(x, pads):
    """model_ref.zero_pad as Concat of zero blocks (pads = left, right, top, bottom); empty blocks left out."""
    left, right, top, bottom = (int(p) for p in pads)
    n, c, h, w = (int(s) for s in x.shape)
    if min(left, right, top, bottom) < 0:
        raise ValueError("concat_zero_pad: negative padding %s" % (pads,))
    parts = ([x.new_zeros(n, c, h, left)] if left else []) + [x] + ([x.new_zeros(n, c, h, right)] if right else [])
    x = torch.cat(parts, 3) if len(parts) > 1 else x
    w += left + right
    parts = ([x.new_zeros(n, c, top, w)] if top else []) + [x] + ([x.new_zeros(n, c, bottom, w)] if bottom else [])
    return torch.cat(parts, 2) if len(parts) > 1 else x


class DepthStep(torch.nn.Module):
    """(image, h0, c0, ..., h6, c6) -> (inv_depth, h0', c0', ..., h6', c6')."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, image, *state):
        xi, nxt = self.net(image, [(state[2 * l], state[2 * l + 1]) for l in range(len(state) // 2)])
        return (xi,) + tuple(t for hc in nxt for t in hc)


class PoseStep(torch.nn.Module):
    """(image, inv_depth, h0, c0, ..., h6, c6) -> (pose_vec, h0', c0', ..., h6', c6')."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, image, inv_depth, *state):
        pv, nxt = self.net(image, inv_depth, [(state[2 * l], state[2 * l + 1]) for l in range(len(state) // 2)])
        return (pv,) + tuple(t for hc in nxt for t in hc)


def opencv_friendly(model):
    """The two renamings of the module docstring, in place."""
    g = model.graph
    consts = {t.name: t for t in g.initializer}
    for n in g.node:
        if n.op_type == "Constant" and len(n.attribute) == 1 and n.attribute[0].name == "value":
            consts[n.output[0]] = n.attribute[0].t
    made = {"identity_to_initializer": 0, "concat_constant_copies": 0}

    def add_initializer(source, name):
        t = onnx.TensorProto()
        t.CopyFrom(source)
        t.name = name
        g.initializer.append(t)
        consts[name] = t

    keep = []
    for n in g.node:
        if n.op_type == "Identity" and n.input[0] in consts:
            add_initializer(consts[n.input[0]], n.output[0])
            made["identity_to_initializer"] += 1
            continue
        if n.op_type == "Concat":
            for k, name in enumerate(n.input):
                if name in consts:
                    copy = "%s_const%d" % (n.output[0], k)
                    add_initializer(consts[name], copy)
                    n.input[k] = copy
                    made["concat_constant_copies"] += 1
        keep.append(n)
    del g.node[:]
    g.node.extend(keep)
    # Constant nodes whose outputs no node reads any more (all copied into initializers).
    used = {i for n in g.node for i in n.input} | {o.name for o in g.output}
    keep = [n for n in g.node if not (n.op_type == "Constant" and n.output[0] not in used)]
    del g.node[:]
    g.node.extend(keep)
    return made


def check_against_spec(model, spec, path):
    def dims(v):
        return [d.dim_value if d.HasField("dim_value") else d.dim_param for d in v.type.tensor_type.shape.dim]

    for kind in ("inputs", "outputs"):
        got = [(v.name, dims(v)) for v in (model.graph.input if kind == "inputs" else model.graph.output)]
        want = [(t["name"], list(t["shape"])) for t in spec[kind]]
        if got != want:
            raise RuntimeError("%s: graph %s %s differ from the interface rdvo computed %s" % (path, kind, got, want))


def write_atomic(path, data):
    tmp = os.path.join(os.path.dirname(path), ".%s.tmp%d" % (os.path.basename(path), os.getpid()))
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def export(step, spec, out_dir, opset):
    gen = torch.Generator().manual_seed(0)
    args = tuple(torch.rand(t["shape"], generator=gen) for t in spec["inputs"])
    # The Concat padding computes what F.pad computes (exactly: both only place zeros).
    model_ref.zero_pad = concat_zero_pad
    with torch.no_grad():
        rewritten = step(*args)
        model_ref.zero_pad = F_PAD
        original = step(*args)
    model_ref.zero_pad = concat_zero_pad
    pad_diff = max(float((a - b).abs().max()) for a, b in zip(rewritten, original))
    if pad_diff != 0.0:
        raise RuntimeError("the Concat padding differs from F.pad by %g" % pad_diff)
    for t, o in zip(rewritten, spec["outputs"]):
        if list(t.shape) != list(o["shape"]):
            raise RuntimeError("output %s: shape %s, rdvo's interface says %s" % (o["name"], list(t.shape), o["shape"]))
    path = os.path.join(out_dir, spec["file"])
    tmp = path + ".export%d" % os.getpid()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TracerWarnings: shapes are fixed by design (the spec's sizes)
        torch.onnx.export(step, args, tmp, opset_version=opset, do_constant_folding=True,
                          input_names=[t["name"] for t in spec["inputs"]],
                          output_names=[t["name"] for t in spec["outputs"]])
    try:
        model = onnx.load(tmp)
    finally:
        os.remove(tmp)
    made = opencv_friendly(model)
    onnx.checker.check_model(model, full_check=True)
    check_against_spec(model, spec, path)
    write_atomic(path, model.SerializeToString())
    return {"file": spec["file"], "ops": sorted({n.op_type for n in model.graph.node}),
            "nodes": len(model.graph.node), "rewrites": made, "pad_rewrite_max_diff": pad_diff}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", required=True)
    ap.add_argument("--spec", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--opset", type=int, required=True)
    a = ap.parse_args()
    with open(a.spec) as f:
        spec = json.load(f)
    cfg = dict(model_ref.DEFAULTS)
    cfg.update(spec["model"])
    torch.set_num_threads(1)
    depth, pose = model_ref.DepthNet(cfg), model_ref.PoseNet(cfg)
    d = torch.load(a.weights)
    depth.load_state_dict({k[6:]: v for k, v in d.items() if k.startswith("depth.")}, strict=True)
    pose.load_state_dict({k[5:]: v for k, v in d.items() if k.startswith("pose.")}, strict=True)
    steps = {"depth": DepthStep(depth).eval(), "pose": PoseStep(pose).eval()}
    graphs = {name: export(step, spec[name], a.out, a.opset) for name, step in steps.items()}
    print(json.dumps({"torch": torch.__version__, "onnx": onnx.__version__, "opset": a.opset, "graphs": graphs}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
