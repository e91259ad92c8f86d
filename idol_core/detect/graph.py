"""Run a parsed .tflite graph (detect/tflite.py) in torch, float32 on the CPU.

Activations of rank 4 are kept as NCHW tensors (TFLite's are NHWC): convolutions run
natively, and the ops whose meaning depends on the layout (reshape, concatenation, mean,
pad, depth-to-space, fully connected) translate their axes. Constants are dequantized
(float16 -> float32) and densified when the model is loaded, so DEQUANTIZE / DENSIFY are
copies at run time. Inputs and outputs keep TFLite's NHWC layout.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from .tflite import Model, Operator

_NHWC_TO_NCHW = (0, 3, 1, 2)
_NCHW_TO_NHWC = (0, 2, 3, 1)
_AXIS_NHWC_TO_NCHW = {0: 0, 1: 2, 2: 3, 3: 1}


def _activation(x: torch.Tensor, code: int) -> torch.Tensor:
    if code == 0:
        return x
    if code == 1:
        return F.relu(x)
    if code == 2:
        return x.clamp(-1.0, 1.0)
    if code == 3:
        return x.clamp(0.0, 6.0)
    if code == 4:
        return torch.tanh(x)
    raise ValueError(f"tflite: unsupported fused activation {code}")


def _same_pad(size: int, kernel: int, stride: int, dilation: int = 1) -> tuple[int, int]:
    """TensorFlow's SAME padding (before, after) for one spatial axis."""
    eff = (kernel - 1) * dilation + 1
    out = -(-size // stride)
    total = max((out - 1) * stride + eff - size, 0)
    return total // 2, total - total // 2


class TfliteGraph(torch.nn.Module):
    """forward(*inputs NHWC float32) -> list of the graph's outputs (TFLite layouts)."""

    def __init__(self, model: Model):
        super().__init__()
        self.model = model
        self._const: dict[int, torch.Tensor] = {}
        for i, t in enumerate(model.tensors):
            if t.data is not None:
                self._const[i] = torch.from_numpy(np.ascontiguousarray(t.data.astype(
                    np.float32 if t.dtype in (np.float16, np.float32) else np.int64)))
        # DEQUANTIZE / DENSIFY of a constant: its output is that constant (in graph order).
        self._alias: dict[int, int] = {}
        for op in model.operators:
            if op.op in ("DEQUANTIZE", "DENSIFY") and self._alias.get(op.inputs[0], op.inputs[0]) in self._const:
                self._alias[op.outputs[0]] = self._alias.get(op.inputs[0], op.inputs[0])
        # Which tensors are stored NCHW at run time: every rank-4 activation.
        self._layout_4d = {i for i, t in enumerate(model.tensors) if len(t.shape) == 4 and t.data is None}
        self._weights: dict[int, tuple[torch.Tensor, torch.Tensor | None]] = {}
        for k, op in enumerate(model.operators):
            if op.op in ("CONV_2D", "DEPTHWISE_CONV_2D", "FULLY_CONNECTED"):
                self._weights[k] = self._prepare_weights(op)

    def _value(self, index: int) -> torch.Tensor:
        """A constant, also when reached through DEQUANTIZE / DENSIFY copies."""
        return self._const[self._alias.get(index, index)]

    def _is_const(self, index: int) -> bool:
        return self._alias.get(index, index) in self._const

    def _prepare_weights(self, op: Operator) -> tuple[torch.Tensor, torch.Tensor | None]:
        w = self._value(op.inputs[1])
        b = self._value(op.inputs[2]) if len(op.inputs) > 2 and op.inputs[2] >= 0 else None
        if op.op == "CONV_2D":  # OHWI -> OIHW
            w = w.permute(0, 3, 1, 2).contiguous()
        elif op.op == "DEPTHWISE_CONV_2D":  # 1HW(C*m) -> (C*m)1HW
            w = w.permute(3, 0, 1, 2).contiguous()
        return w, b

    @torch.no_grad()
    def forward(self, *inputs: torch.Tensor) -> list[torch.Tensor]:
        env: dict[int, torch.Tensor] = {}
        for index, x in zip(self.model.inputs, inputs):
            x = x.float()
            env[index] = x.permute(*_NHWC_TO_NCHW).contiguous() if index in self._layout_4d else x
        for k, op in enumerate(self.model.operators):
            if op.op in ("DEQUANTIZE", "DENSIFY") and self._is_const(op.inputs[0]):
                continue  # constants are resolved when used
            env[op.outputs[0]] = self._run(k, op, env)
        out = []
        for index in self.model.outputs:
            y = env[index]
            out.append(y.permute(*_NCHW_TO_NHWC).contiguous() if index in self._layout_4d else y)
        return out

    def _operand(self, index: int, env: dict[int, torch.Tensor], like_4d: bool) -> torch.Tensor:
        """An elementwise operand: an activation, or a constant broadcast in NCHW."""
        if index in env:
            return env[index]
        c = self._value(index)
        if like_4d:
            if c.dim() == 4:
                return c.permute(*_NHWC_TO_NCHW)
            if c.dim() >= 1 and c.shape[-1] > 1:  # [..., C] -> [1, C, 1, 1]
                return c.reshape(1, -1, 1, 1)
        return c

    def _run(self, k: int, op: Operator, env: dict[int, torch.Tensor]) -> torch.Tensor:
        o = op.options
        name = op.op
        if name == "CONV_2D" or name == "DEPTHWISE_CONV_2D":
            x = env[op.inputs[0]]
            w, b = self._weights[k]
            sh, sw = o["stride_h"], o["stride_w"]
            dh, dw = o["dilation_h"], o["dilation_w"]
            if o["padding"] == 0:  # SAME
                ph, pw = _same_pad(x.shape[2], w.shape[2], sh, dh), _same_pad(x.shape[3], w.shape[3], sw, dw)
                x = F.pad(x, (pw[0], pw[1], ph[0], ph[1]))
            groups = x.shape[1] if name == "DEPTHWISE_CONV_2D" else 1
            y = F.conv2d(x, w, b, stride=(sh, sw), dilation=(dh, dw), groups=groups)
            return _activation(y, o["activation"])
        if name == "MAX_POOL_2D":
            x = env[op.inputs[0]]
            kh, kw, sh, sw = o["filter_h"], o["filter_w"], o["stride_h"], o["stride_w"]
            if o["padding"] == 0:
                ph, pw = _same_pad(x.shape[2], kh, sh), _same_pad(x.shape[3], kw, sw)
                x = F.pad(x, (pw[0], pw[1], ph[0], ph[1]), value=float("-inf"))
            return _activation(F.max_pool2d(x, (kh, kw), (sh, sw)), o["activation"])
        if name == "ADD":
            four = op.outputs[0] in self._layout_4d
            a = self._operand(op.inputs[0], env, four)
            c = self._operand(op.inputs[1], env, four)
            return _activation(a + c, o["activation"])
        if name == "PRELU":
            x = env[op.inputs[0]]
            alpha = self._operand(op.inputs[1], env, x.dim() == 4)
            return torch.where(x >= 0, x, x * alpha)
        if name == "LOGISTIC":
            return torch.sigmoid(env[op.inputs[0]])
        if name == "PAD":
            x = env[op.inputs[0]]
            pads = self._value(op.inputs[1]).long().tolist()  # [[before, after]] per NHWC axis
            if x.dim() == 4:
                pads = [pads[a] for a in _NHWC_TO_NCHW]  # the NHWC axis of each NCHW dim
            flat: list[int] = []
            for before, after in reversed(pads):
                flat += [before, after]
            return F.pad(x, flat)
        if name == "RESIZE_BILINEAR":
            x = env[op.inputs[0]]
            size = self._value(op.inputs[1]).long().tolist()
            if o["align_corners"]:
                return F.interpolate(x, size=size, mode="bilinear", align_corners=True)
            if not o["half_pixel_centers"]:
                raise ValueError("tflite: RESIZE_BILINEAR without half-pixel centres is not supported")
            return F.interpolate(x, size=size, mode="bilinear", align_corners=False)
        if name == "DEPTH_TO_SPACE":  # TF order (DCR): channel = (i * bs + j) * C + c
            x = env[op.inputs[0]]
            bs = o["block_size"]
            n, ch, h, w = x.shape
            c = ch // (bs * bs)
            return x.reshape(n, bs, bs, c, h, w).permute(0, 3, 4, 1, 5, 2).reshape(n, c, h * bs, w * bs)
        if name == "RESHAPE":
            x = env[op.inputs[0]]
            if x.dim() == 4:
                x = x.permute(*_NCHW_TO_NHWC)
            shape = list(self.model.tensors[op.outputs[0]].shape)
            y = x.reshape(shape)
            return y.permute(*_NHWC_TO_NCHW).contiguous() if op.outputs[0] in self._layout_4d else y
        if name == "CONCATENATION":
            xs = [self._operand(i, env, op.outputs[0] in self._layout_4d) for i in op.inputs]
            rank = len(self.model.tensors[op.outputs[0]].shape)
            axis = o["axis"] % rank
            if op.outputs[0] in self._layout_4d:
                axis = _AXIS_NHWC_TO_NCHW[axis]
            return _activation(torch.cat(xs, dim=axis), o["activation"])
        if name == "MEAN":
            x = env[op.inputs[0]]
            axes = [a % x.dim() for a in self._value(op.inputs[1]).long().reshape(-1).tolist()]
            if x.dim() == 4:
                axes = [_AXIS_NHWC_TO_NCHW[a] for a in axes]
            y = x.mean(dim=axes, keepdim=bool(o["keep_dims"]))
            if x.dim() == 4 and o["keep_dims"] and op.outputs[0] not in self._layout_4d:
                y = y.permute(*_NCHW_TO_NHWC)
            return y
        if name == "FULLY_CONNECTED":
            x = env[op.inputs[0]]
            if x.dim() == 4:
                x = x.permute(*_NCHW_TO_NHWC)
            w, b = self._weights[k]
            y = F.linear(x.reshape(-1, w.shape[1]), w, b)
            if o["keep_num_dims"]:
                y = y.reshape(*x.shape[:-1], w.shape[0])
            return _activation(y, o["activation"])
        if name in ("DEQUANTIZE", "DENSIFY"):
            return env[op.inputs[0]].float()
        raise ValueError(f"tflite: operator {name} is not implemented")
