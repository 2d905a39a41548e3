#!/usr/bin/env python3
"""Checks `medirl infer` against an independent reading of the weights file.

Plain Python, no third-party packages: parses the safetensors file and the features
.npy by hand, runs the architecture in its metadata with PyTorch's conventions
(Conv2d weight [out, in, kh, kw] as cross-correlation with zero padding k//2, then ReLU,
then BatchNorm2d in eval mode with running statistics; MaxPool2d(2, ceil_mode=True);
nearest x2 upsampling cropped to the skip's size; cat along channels; softplus), and
compares with the cost.npy that `medirl infer` wrote.

usage: verify_weights.py WEIGHTS.safetensors FEATURES.npy COST.npy
Prints the largest absolute difference; exits 1 if it is above 1e-4.
"""
import ast
import json
import math
import struct
import sys


def read_safetensors(path):
    data = open(path, "rb").read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    body = data[8 + n :]
    tensors = {}
    for name, info in header.items():
        start, end = info["data_offsets"]
        raw = body[start:end]
        if info["dtype"] == "F32":
            tensors[name] = (info["shape"], list(struct.unpack("<%df" % (len(raw) // 4), raw)))
        elif info["dtype"] == "I64":
            tensors[name] = (info["shape"], list(struct.unpack("<%dq" % (len(raw) // 8), raw)))
    return meta, tensors


def read_npy(path):
    data = open(path, "rb").read()
    assert data[:6] == b"\x93NUMPY"
    major = data[6]
    if major == 1:
        (hlen,) = struct.unpack("<H", data[8:10])
        start = 10
    else:
        (hlen,) = struct.unpack("<I", data[8:12])
        start = 12
    header = ast.literal_eval(data[start : start + hlen].decode("latin1"))
    assert not header["fortran_order"], "C order only"
    raw = data[start + hlen :]
    code = {"<f4": "f", "<f8": "d"}[header["descr"]]
    size = struct.calcsize(code)
    return list(header["shape"]), list(struct.unpack("<%d%s" % (len(raw) // size, code), raw))


# A tensor is (C, H, W, values) for one map; values[c][y][x] flattened.
def conv(x, weight, bias, k):
    c_in, h, w, v = x
    (out, _, _, _), wv = weight
    p = k // 2
    res = []
    for o in range(out):
        for yy in range(h):
            for xx in range(w):
                s = bias[o]
                for i in range(c_in):
                    for ky in range(k):
                        iy = yy + ky - p
                        if iy < 0 or iy >= h:
                            continue
                        for kx in range(k):
                            ix = xx + kx - p
                            if 0 <= ix < w:
                                s += wv[((o * c_in + i) * k + ky) * k + kx] * v[(i * h + iy) * w + ix]
                res.append(s)
    return (out, h, w, res)


def relu_bn(x, t, name, eps):
    c, h, w, v = x
    g, b = t[name + "_bn.weight"][1], t[name + "_bn.bias"][1]
    m, var = t[name + "_bn.running_mean"][1], t[name + "_bn.running_var"][1]
    out = []
    for i, a in enumerate(v):
        ch = i // (h * w)
        out.append(g[ch] * (max(a, 0.0) - m[ch]) / math.sqrt(var[ch] + eps) + b[ch])
    return (c, h, w, out)


def max_pool(x):
    c, h, w, v = x
    ho, wo = (h + 1) // 2, (w + 1) // 2
    out = []
    for ch in range(c):
        for y in range(ho):
            for xx in range(wo):
                cells = [
                    v[(ch * h + iy) * w + ix]
                    for iy in range(2 * y, min(2 * y + 2, h))
                    for ix in range(2 * xx, min(2 * xx + 2, w))
                ]
                out.append(max(cells))
    return (c, ho, wo, out)


def upsample(x, th, tw):
    c, h, w, v = x
    return (c, th, tw, [v[(ch * h + y // 2) * w + xx // 2] for ch in range(c) for y in range(th) for xx in range(tw)])


def standardise(meta, features):
    """Applies medirl.input_standardisation (networks trained on dataset shards)."""
    if "medirl.input_standardisation" not in meta:
        return features
    s = json.loads(meta["medirl.input_standardisation"])
    c, h, w, v = features
    plane = h * w
    return (c, h, w, [(x - s["mean"][i // plane]) / s["std"][i // plane] for i, x in enumerate(v)])


def run(meta, t, features):
    arch = json.loads(meta["medirl.architecture"])
    eps = float(meta.get("medirl.batch_norm_epsilon", "1e-05"))
    values, prev = {"input": standardise(meta, features)}, "input"
    for layer in arch["layers"]:
        name, op = layer["name"], layer["op"]
        inputs = [values[i] for i in (layer.get("inputs") or [prev])]
        if isinstance(op, dict) and "conv" in op:
            k = op["conv"]["kernel_size"]
            y = conv(inputs[0], t[name + ".weight"], t[name + ".bias"][1], k)
            if op["conv"].get("relu_bn", True):
                y = relu_bn(y, t, name, eps)
        elif op == "max_pool2":
            y = max_pool(inputs[0])
        elif isinstance(op, dict) and "upsample2" in op:
            target = values[op["upsample2"].get("size_of") or "input"]
            y = upsample(inputs[0], target[1], target[2])
        elif op == "concat":
            h, w = inputs[0][1], inputs[0][2]
            y = (sum(i[0] for i in inputs), h, w, [a for i in inputs for a in i[3]])
        values[name] = y
        prev = name
    z = values[prev][3]
    return [max(a, 0.0) + math.log1p(math.exp(-abs(a))) for a in z]


def main():
    weights, features_path, cost_path = sys.argv[1:4]
    meta, tensors = read_safetensors(weights)
    shape, f = read_npy(features_path)
    if len(shape) == 3:
        shape = [1] + shape
    n, c, h, w = shape
    _, expected = read_npy(cost_path)
    worst = 0.0
    for item in range(n):
        per = c * h * w
        cost = run(meta, tensors, (c, h, w, f[item * per : (item + 1) * per]))
        for a, b in zip(cost, expected[item * h * w : (item + 1) * h * w]):
            worst = max(worst, abs(a - b))
    print("max |cost difference| = %.3g over %d map(s) of %dx%d" % (worst, n, h, w))
    sys.exit(0 if worst <= 1e-4 else 1)


if __name__ == "__main__":
    main()
