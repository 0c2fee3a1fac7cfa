"""The local appearance branch on ONNX Runtime, for the predictor on a CPU.

Where the published score is the branch's alone, scoring a frame is the branch's few
convolutions. torch ran them in 5 to 7 ms on one thread (112 x 304 working image, the
replicated borders a third of it), ONNX Runtime in about 3, to 1e-7 of torch's scores. The
graph is written here from the branch's layers (edge padding, convolution, ReLU), not
exported, so no exporter is needed; a publish writes it and opens its session in about 2
ms (the first also imports onnx and ONNX Runtime, about 0.8 s).
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from online_trav.model.inference import fold_batchnorm
from online_trav.model.local import LocalAppearance, with_context

OPSET = 17
IR_VERSION = 8
"""The oldest ONNX file format that opset 17 allows: onnx stamps its own newest by default
(14 for onnx 1.24), which older ONNX Runtime builds refuse."""


class OnnxBranch:
    """A published branch's logits (``LocalAppearance.forward``) from ONNX Runtime, on
    ``threads`` threads. Built from a copy: training the branch later does not change it."""

    def __init__(self, branch: LocalAppearance, threads: int = 1) -> None:
        try:
            import onnx  # noqa: F401 - branch_graph writes the graph with it
            import onnxruntime as ort
        except ImportError as exc:
            raise RuntimeError(
                "online.predictor_runtime onnxruntime needs the onnxruntime and onnx packages"
                " (pip install onnxruntime onnx), or set it to torch"
            ) from exc

        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.context = branch.context
        self._session = ort.InferenceSession(
            branch_graph(branch), options, providers=["CPUExecutionProvider"]
        )

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised B x 3 x H x W images (on the CPU) -> B x H x W logits."""
        if self.context:
            x = with_context(x)
        inputs = x.detach().to("cpu", torch.float32).contiguous().numpy()
        return torch.from_numpy(self._session.run(None, {"images": inputs})[0][:, 0])


def branch_graph(branch: LocalAppearance) -> bytes:
    """The serialised ONNX model of the branch's layers, its BatchNorms folded (in eval
    mode, as the predictor scores)."""
    from onnx import TensorProto, helper, numpy_helper

    layers = branch.layers
    if any(isinstance(layer, nn.BatchNorm2d) for layer in layers):
        layers = fold_batchnorm(copy.deepcopy(branch).eval()).layers
    nodes, weights, name = [], [], "images"
    for i, layer in enumerate(layers):
        out = f"x{i}"
        if isinstance(layer, nn.Conv2d):
            conv = [name, f"w{i}", f"b{i}"]
            weights += [
                numpy_helper.from_array(layer.weight.detach().cpu().float().numpy(), f"w{i}"),
                numpy_helper.from_array(_bias(layer), f"b{i}"),
            ]
            pad = _edge_padding(layer)
            if pad:
                pads = np.array([0, 0, pad, pad] * 2, dtype=np.int64)
                weights.append(numpy_helper.from_array(pads, f"p{i}"))
                nodes.append(helper.make_node("Pad", [name, f"p{i}"], [f"pad{i}"], mode="edge"))
                conv[0] = f"pad{i}"
            nodes.append(
                helper.make_node(
                    "Conv", conv, [out], dilations=list(layer.dilation),
                    kernel_shape=list(layer.kernel_size), strides=list(layer.stride),
                )
            )
        elif isinstance(layer, nn.ReLU):
            nodes.append(helper.make_node("Relu", [name], [out]))
        elif isinstance(layer, nn.Identity):
            continue
        else:
            raise TypeError(f"the ONNX branch has no rule for {type(layer).__name__}")
        name = out
    nodes.append(helper.make_node("Identity", [name], ["logits"]))
    channels = layers[0].in_channels
    graph = helper.make_graph(
        nodes,
        "local_appearance",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["B", channels, "H", "W"])],
        [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["B", 1, "H", "W"])],
        weights,
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], ir_version=IR_VERSION
    )
    return model.SerializeToString()


def _bias(conv: nn.Conv2d) -> np.ndarray:
    if conv.bias is None:
        return np.zeros(conv.out_channels, dtype=np.float32)
    return conv.bias.detach().cpu().float().numpy()


def _edge_padding(conv: nn.Conv2d) -> int:
    """The replicated border a branch convolution pads by (0 for the 1 x 1 layers)."""
    if conv.groups != 1:
        raise TypeError(f"the ONNX branch has no rule for grouped convolutions: {conv}")
    pad = conv.padding
    if pad == (0, 0):
        return 0
    if conv.padding_mode != "replicate" or pad[0] != pad[1]:
        raise TypeError(f"the ONNX branch pads only square replicated borders, not {conv}")
    return pad[0]
