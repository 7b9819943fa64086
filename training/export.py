"""ONNX export (opset 17, built with onnx.helper) and the head file.

Graph: input `rgb` [N, 3, H, W] float in [0, 1]; outputs `features`
[N, D, H/4, W/4] (L2-normalised over D) and `traversability`
[N, 1, H/4, W/4] in [0, 1]. N, H, W are dynamic.

Head file (JSON, read by `plantnav::head::CosineHead`): the scale and
L2-normalised rows, each mapped to a base class (plant, artificial_object,
ground).
"""

import json
import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from model import CONVS, NORM_EPS, conv_pad

OPSET = 17
CLASSES = ["plant", "artificial_object", "ground"]


def _conv_node(name, inp, out, params, stride, dilation, inits):
    w = np.asarray(params[name]["w"], np.float32)
    b = np.asarray(params[name]["b"], np.float32)
    inits += [numpy_helper.from_array(w, f"{name}.w"), numpy_helper.from_array(b, f"{name}.b")]
    pad = conv_pad(w.shape[-1], dilation)
    return helper.make_node(
        "Conv",
        [inp, f"{name}.w", f"{name}.b"],
        [out],
        name=name,
        strides=[stride, stride],
        dilations=[dilation, dilation],
        pads=[pad, pad, pad, pad],
        kernel_shape=list(w.shape[2:]),
    )


def build_onnx(params, dim):
    """The network of `model.forward` as an ONNX ModelProto."""
    inits, nodes = [], []
    spec = {name: (s, d) for name, _, _, _, s, d in CONVS}

    def conv_relu(name, inp, relu=True):
        out = f"{name}.out"
        nodes.append(_conv_node(name, inp, out, params, *spec.get(name, (1, 1)), inits))
        if not relu:
            return out
        nodes.append(helper.make_node("Relu", [out], [f"{name}.relu"]))
        return f"{name}.relu"

    x = conv_relu("c1", "rgb")
    x = conv_relu("c2", x)
    f4 = conv_relu("c3", x)
    x = conv_relu("c4", f4)
    x = conv_relu("c5", x)
    x = conv_relu("c6", x)
    inits.append(numpy_helper.from_array(np.array([1, 1, 2, 2], np.float32), "up.scales"))
    nodes.append(
        helper.make_node(
            "Resize",
            [x, "", "up.scales"],
            ["up.out"],
            mode="nearest",
            coordinate_transformation_mode="asymmetric",
            nearest_mode="floor",
        )
    )
    nodes.append(helper.make_node("Concat", [f4, "up.out"], ["cat.out"], axis=1))
    x = conv_relu("fuse", "cat.out")
    raw = conv_relu("feat", x, relu=False)
    nodes.append(helper.make_node("ReduceL2", [raw], ["norm"], axes=[1], keepdims=1))
    inits.append(numpy_helper.from_array(np.array(NORM_EPS, np.float32), "eps"))
    nodes.append(helper.make_node("Max", ["norm", "eps"], ["norm.clamped"]))
    nodes.append(helper.make_node("Div", [raw, "norm.clamped"], ["features"]))
    t = conv_relu("trav1", "features")
    t = conv_relu("trav2", t, relu=False)
    nodes.append(helper.make_node("Sigmoid", [t], ["traversability"]))

    graph = helper.make_graph(
        nodes,
        "plantnav_scene_model",
        [helper.make_tensor_value_info("rgb", TensorProto.FLOAT, ["N", 3, "H", "W"])],
        [
            helper.make_tensor_value_info("features", TensorProto.FLOAT, ["N", dim, "H4", "W4"]),
            helper.make_tensor_value_info("traversability", TensorProto.FLOAT, ["N", 1, "H4", "W4"]),
        ],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="plantnav-training")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def write_atomically(path, data):
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def head_json(rows, scale):
    """rows: (class index, unit weight) pairs."""
    out = [
        {"class": CLASSES[c], "origin": "base", "weight": [float(v) for v in np.asarray(w, np.float32)]}
        for c, w in rows
    ]
    return {"dim": int(len(rows[0][1])), "scale": float(scale), "rows": out}


def save(params, rows, scale, onnx_path, head_path):
    model = build_onnx(params, len(rows[0][1]))
    write_atomically(onnx_path, model.SerializeToString())
    write_atomically(head_path, json.dumps(head_json(rows, scale), indent=1).encode())
