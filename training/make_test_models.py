"""Writes the malformed ONNX models that plantnav-ort's tests must reject.

    python training/make_test_models.py plugins/ort/tests/data
"""

import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def model(inputs, outputs, nodes, inits):
    g = helper.make_graph(nodes, "bad", inputs, outputs, inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)], producer_name="plantnav-tests")
    m.ir_version = 8
    onnx.checker.check_model(m)
    return m


def conv(inp, out, cin, cout, name):
    w = numpy_helper.from_array(np.full((cout, cin, 4, 4), 0.1, np.float32), f"{name}.w")
    return helper.make_node("Conv", [inp, f"{name}.w"], [out], strides=[4, 4]), w


def build(dim=32, input_name="rgb", with_trav=True, feature_rank=4):
    f = lambda n, shape: helper.make_tensor_value_info(n, TensorProto.FLOAT, shape)
    nodes, inits = [], []
    n, w = conv(input_name, "features4", 3, dim, "f")
    nodes.append(n)
    inits.append(w)
    outputs = []
    if feature_rank == 4:
        nodes.append(helper.make_node("Identity", ["features4"], ["features"]))
        outputs.append(f("features", ["N", dim, "H4", "W4"]))
    else:
        inits.append(numpy_helper.from_array(np.array([0, dim, -1], np.int64), "shape3"))
        nodes.append(helper.make_node("Reshape", ["features4", "shape3"], ["features"]))
        outputs.append(f("features", ["N", dim, "HW"]))
    if with_trav:
        n, w = conv(input_name, "t", 3, 1, "t")
        nodes += [n, helper.make_node("Sigmoid", ["t"], ["traversability"])]
        inits.append(w)
        outputs.append(f("traversability", ["N", 1, "H4", "W4"]))
    return model([f(input_name, ["N", 3, "H", "W"])], outputs, nodes, inits)


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    cases = {
        "dim16.onnx": build(dim=16),
        "missing_traversability.onnx": build(with_trav=False),
        "features_rank3.onnx": build(feature_rank=3),
        "wrong_input_name.onnx": build(input_name="image"),
    }
    for name, m in cases.items():
        onnx.save(m, os.path.join(out, name))
    print(f"wrote {len(cases)} models to {out}")


if __name__ == "__main__":
    main()
