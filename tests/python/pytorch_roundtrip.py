#!/usr/bin/env python3
"""Runs medirl's weights in PyTorch and compares the cost with `medirl infer`'s.

Builds the network from the architecture in the weights' metadata (`medirl.architecture`,
docs/formats.md), loads the tensors by name (strict `load_state_dict`), applies the input
standardisation recorded in `medirl.input_standardisation` (when there is one) to the raw
features, runs the forward pass in eval mode and compares the cost softplus(z) with
COST.npy.

usage: pytorch_roundtrip.py WEIGHTS.safetensors FEATURES.npy COST.npy

FEATURES.npy is what `medirl infer --features` was given ([C][H][W] or [N][C][H][W]);
COST.npy is the cost.npy it wrote ([H][W] or [N][H][W]). A cell matches when
|torch - medirl| <= 1e-4 * max(|medirl|, 1e-6). Exit 0 when every cell matches, 1 naming
the worst cell otherwise, 2 on unreadable or mismatched inputs.
Needs only torch, numpy and safetensors.
"""
import json
import sys

import numpy
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors import safe_open
from safetensors.torch import load_file

RELATIVE_TOLERANCE = 1e-4
# Costs below this are compared against it, so a cost of 0 does not divide by 0.
FLOOR = 1e-6


class InputError(Exception):
    pass


def is_conv(op):
    return isinstance(op, dict) and "conv" in op


def relu_bn(op):
    return op["conv"].get("relu_bn", True)


def build(path):
    """The architecture, the modules (loaded, eval mode) and the standardisation or None."""
    with safe_open(path, "pt") as f:
        meta = f.metadata() or {}
    if "medirl.architecture" not in meta:
        raise InputError(f"{path}: no medirl.architecture in the safetensors metadata")
    arch = json.loads(meta["medirl.architecture"])
    eps = float(meta.get("medirl.batch_norm_epsilon", "1e-05"))
    standardisation = meta.get("medirl.input_standardisation")
    standardisation = json.loads(standardisation) if standardisation else None
    modules, channels, prev = nn.ModuleDict(), {"input": arch["input_channels"]}, "input"
    for layer in arch["layers"]:
        name, op = layer["name"], layer["op"]
        inputs = layer.get("inputs") or [prev]
        if is_conv(op):
            c = op["conv"]
            k, out = c["kernel_size"], c["out_channels"]
            modules[name] = nn.Conv2d(channels[inputs[0]], out, k, padding=k // 2)
            if relu_bn(op):
                modules[name + "_bn"] = nn.BatchNorm2d(out, eps=eps)
            channels[name] = out
        elif op == "concat":
            channels[name] = sum(channels[i] for i in inputs)
        else:
            channels[name] = channels[inputs[0]]
        prev = name
    state = load_file(path)
    # `num_batches_tracked` is optional in the file; PyTorch's strict load wants it.
    for key, value in modules.state_dict().items():
        if key.endswith("num_batches_tracked") and key not in state:
            state[key] = value
    try:
        modules.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise InputError(f"{path}: the tensors do not fit the architecture: {e}") from e
    return arch, modules.eval(), standardisation


@torch.no_grad()
def cost_map(arch, modules, x):
    """x: float32 [N, C, H, W] standardised features. Returns softplus(z), [N, H, W]."""
    values, prev = {"input": x}, "input"
    for layer in arch["layers"]:
        name, op = layer["name"], layer["op"]
        inputs = [values[i] for i in (layer.get("inputs") or [prev])]
        if is_conv(op):
            y = modules[name](inputs[0])
            if relu_bn(op):
                y = modules[name + "_bn"](F.relu(y))  # conv -> ReLU -> BN
        elif op == "max_pool2":
            y = F.max_pool2d(inputs[0], 2, ceil_mode=True)  # ceil(n/2), partial last window
        elif isinstance(op, dict) and "upsample2" in op:
            target = values[op["upsample2"].get("size_of") or "input"]
            y = F.interpolate(inputs[0], scale_factor=2, mode="nearest")
            y = y[..., : target.shape[2], : target.shape[3]]  # crop back to the skip's size
        elif op == "concat":
            y = torch.cat(inputs, dim=1)
        else:
            raise InputError(f"unknown layer op {op!r} (layer {name})")
        values[name] = y
        prev = name
    # threshold=1000 keeps softplus exact where PyTorch's default turns to the identity.
    return F.softplus(values[prev], threshold=1000.0)[:, 0]


def load_npy(path, what):
    try:
        return numpy.load(path)
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a readable .npy ({what}): {e}") from e


def main(argv):
    if len(argv) != 4:
        print("usage: pytorch_roundtrip.py WEIGHTS.safetensors FEATURES.npy COST.npy", file=sys.stderr)
        return 2
    weights_path, features_path, cost_path = argv[1:4]
    try:
        arch, modules, standardisation = build(weights_path)
        features = load_npy(features_path, "features").astype(numpy.float32)
        expected = load_npy(cost_path, "cost").astype(numpy.float64)
        if features.ndim == 3:
            features = features[None]
        if features.ndim != 4:
            raise InputError(f"{features_path}: shape {list(features.shape)}, want [C][H][W] or [N][C][H][W]")
        n, c, h, w = features.shape
        if c != arch["input_channels"]:
            raise InputError(
                f"{features_path}: {c} channels, {weights_path} expects {arch['input_channels']}"
            )
        if expected.shape not in ((h, w), (n, h, w)) or (expected.ndim == 2 and n != 1):
            raise InputError(
                f"{cost_path}: shape {list(expected.shape)}, the features give {[n, h, w]}"
            )
        expected = expected.reshape(n, h, w)
        if standardisation:
            mean = numpy.asarray(standardisation["mean"], dtype=numpy.float32)
            std = numpy.asarray(standardisation["std"], dtype=numpy.float32)
            if mean.shape != (c,) or std.shape != (c,):
                raise InputError(f"{weights_path}: the input standardisation is not of {c} channels")
            # As medirl infer does it: (x - mean[c]) / std[c], in float32.
            features = (features - mean[None, :, None, None]) / std[None, :, None, None]
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    got = cost_map(arch, modules, torch.from_numpy(numpy.ascontiguousarray(features))).double().numpy()
    relative = numpy.abs(got - expected) / numpy.maximum(numpy.abs(expected), FLOOR)
    worst = numpy.unravel_index(int(numpy.argmax(relative)), relative.shape)
    m, r, col = (int(i) for i in worst)
    print(
        f"{n * h * w} cells, {arch['name']} ({arch['input_channels']} channels): "
        f"largest relative difference {relative[worst]:.3e} at map {m} cell ({r}, {col}) "
        f"(torch {got[worst]:.9g}, medirl {expected[worst]:.9g}); "
        f"largest absolute {numpy.abs(got - expected).max():.3e}"
    )
    if relative[worst] <= RELATIVE_TOLERANCE:
        return 0
    print(
        f"mismatch: map {m} cell ({r}, {col}) differs by {relative[worst]:.3e} relative "
        f"(> {RELATIVE_TOLERANCE:g})",
        file=sys.stderr,
    )
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
