"""ONNX form of a bundle's per-agent MLP, built from the weights with `onnx.helper` (no torch).

Graph: input `observations` (M, obs_dim) float32 → outputs `q_values` (M, n_actions) and
`actions` (M,) int64 (argmax). Agents are batched as a (M, 1, in) @ (M, in, out) MatMul, the same
arithmetic as `mlp_forward`. Needs the `onnx` package (the `onnx` extra); running it needs
`onnxruntime`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from uavctl.policy.bundle import NetworkSpec


def write_onnx(
    path: str | Path,
    network: NetworkSpec,
    weights: list[tuple[NDArray[np.float32], NDArray[np.float32]]],
) -> None:
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    m = network.n_agents
    inits = [numpy_helper.from_array(np.array([m, 1, network.obs_dim], np.int64), "in_shape")]
    inits.append(numpy_helper.from_array(np.array([m, network.n_actions], np.int64), "out_shape"))
    nodes = [helper.make_node("Reshape", ["observations", "in_shape"], ["h0"])]
    last = len(weights) - 1
    act_op = "Relu" if network.activation == "relu" else "Tanh"
    for i, (w, b) in enumerate(weights):
        inits.append(numpy_helper.from_array(np.asarray(w, np.float32), f"w{i}"))
        inits.append(numpy_helper.from_array(np.asarray(b, np.float32)[:, None, :], f"b{i}"))
        nodes.append(helper.make_node("MatMul", [f"h{i}", f"w{i}"], [f"m{i}"]))
        out = f"a{i}" if i < last else "q3d"
        nodes.append(helper.make_node("Add", [f"m{i}", f"b{i}"], [out]))
        if i < last:
            nodes.append(helper.make_node(act_op, [out], [f"h{i + 1}"]))
    nodes.append(helper.make_node("Reshape", ["q3d", "out_shape"], ["q_values"]))
    nodes.append(helper.make_node("ArgMax", ["q_values"], ["actions"], axis=1, keepdims=0))
    graph = helper.make_graph(
        nodes,
        "uavctl_dqn_policy",
        [helper.make_tensor_value_info("observations", TensorProto.FLOAT, [m, network.obs_dim])],
        [
            helper.make_tensor_value_info("q_values", TensorProto.FLOAT, [m, network.n_actions]),
            helper.make_tensor_value_info("actions", TensorProto.INT64, [m]),
        ],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8  # readable by onnxruntime releases from 1.10 on
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


class OnnxPolicy:
    """`act(observations (M, obs_dim)) -> (M,)` through onnxruntime (controllers without torch)."""

    def __init__(self, path: str | Path) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1  # a few hundred FLOPs: threads only add latency
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

    def q_values(self, observations: NDArray[np.float32]) -> NDArray[np.float32]:
        obs = np.asarray(observations, dtype=np.float32)
        return self.session.run(["q_values"], {"observations": obs})[0]

    def act(self, observations: NDArray[np.float32]) -> NDArray[np.int64]:
        obs = np.asarray(observations, dtype=np.float32)
        return self.session.run(["actions"], {"observations": obs})[0].astype(np.int64)
