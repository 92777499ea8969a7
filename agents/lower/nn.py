"""The batched layers and kernels of MADDPG's networks: stacked per-agent linear layers, the
bfloat16 ReLU and last layer, the choice of the update's matmul dtype, and the update's
per-agent gradient clipping and fused target averaging.

Each piece is a plain ``torch.nn`` building block; :mod:`agents.lower.policies` assembles them into
the actors and critics. Measurements of each kernel: docs/performance.md.
"""

from __future__ import annotations

import math
from typing import Any

import torch as th
from torch import nn

TRAIN_DTYPES = ("auto", "float32", "bfloat16")


def native_bf16_matmul(device: th.device | str = "cpu") -> bool:
    """Whether bfloat16 matmuls run natively (and faster than float32) on ``device``: a CPU with
    AMX tiles (oneDNN uses them), never CUDA here (float32 is fast enough there)."""
    if th.device(device).type != "cpu":
        return False
    is_amx = getattr(th.cpu, "_is_amx_tile_supported", None)
    try:
        return bool(is_amx()) if is_amx is not None else False
    except RuntimeError:  # pragma: no cover - CPU query failed
        return False


def resolve_train_dtype(train_dtype: str, device: th.device | str = "cpu") -> th.dtype:
    """The matmul dtype of MADDPG's update for ``train_dtype`` in :data:`TRAIN_DTYPES`.

    ``"bfloat16"`` is mixed precision in the update only: the matmuls of the critics (all layers
    but the last) and of the actors' passes inside the update take bfloat16 inputs and accumulate in
    float32, while the weights, Adam's state, the Q outputs, the targets and the losses stay float32
    (the critics' last weighted sum is rounded to bfloat16 before its float32 bias is added, see
    :class:`ScalarHead`).
    Acting (``predict``) always runs in float32. ``"auto"`` picks bfloat16 where it runs natively
    (:func:`native_bf16_matmul`) and float32 elsewhere.
    """
    if train_dtype not in TRAIN_DTYPES:
        raise ValueError(f"train_dtype must be one of {TRAIN_DTYPES}, got {train_dtype!r}")
    if train_dtype == "auto":
        return th.bfloat16 if native_bf16_matmul(device) else th.float32
    return th.bfloat16 if train_dtype == "bfloat16" else th.float32


class StackedLinear(nn.Module):
    """G independent linear layers applied as one batched matmul.

    :param n_groups: G, the number of weight sets.
    :param in_features: input size.
    :param out_features: output size.
    """

    def __init__(self, n_groups: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.n_groups, self.in_features, self.out_features = n_groups, in_features, out_features
        self.weight = nn.Parameter(th.empty(n_groups, in_features, out_features))
        self.bias = nn.Parameter(th.empty(n_groups, out_features))
        # nn.Linear's default initialisation, per group
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward_t(self, x: th.Tensor, groups: th.Tensor | None = None) -> th.Tensor:
        """The same layer on feature-major activations, one fused ``baddbmm`` (bias + w^T x).

        With the batch as the last (contiguous) axis every activation and its gradient stays one
        dense block, so the element-wise work (activations, their backward) runs on contiguous memory.

        :param x: (N, in, B) inputs of N slots. :param groups: (N,) group of each slot
        (None: slot n uses group n, N == G); in x's dtype. :return: (N, out, B)."""
        if groups is None:
            w, b = self.weight, self.bias
        else:
            w, b = self.weight[groups], self.bias[groups]
        if x.dtype != w.dtype:  # reduced-precision compute (CentralCritic.compute_dtype): cast the weights
            w, b = w.to(x.dtype), b.to(x.dtype)
        return th.baddbmm(b.unsqueeze(-1), w.transpose(1, 2), x)

    def forward(self, x: th.Tensor, groups: th.Tensor | None = None) -> th.Tensor:
        """:param x: (B, N, in) inputs of N slots. :param groups: (N,) group of each slot
        (None: slot n uses group n, N == G). :return: (B, N, out)."""
        return self.forward_t(x.permute(1, 2, 0), groups).permute(2, 0, 1)


#: the integer type of each float type's bits (same width): an IEEE float's sign bit is the integer's
INT_VIEW = {th.bfloat16: th.int16, th.float16: th.int16}


class SignBitReLU(th.autograd.Function):
    """ReLU through the integer view of the floats' bits: ``max(bits, 0)`` as integers is ``max(x, 0)``
    as floats (positive floats are positive integers, every negative float has the sign bit set),
    so it runs as the CPU's native integer max instead of bfloat16's ReLU (which converts to
    float32 and back); the backward (``grad where y > 0``) is ``threshold_backward`` on the integer
    views. For 16-bit floats only: on float32 ``torch.relu_`` is faster (docs/performance.md).

    In place on ``x`` unless it is a view (see :func:`activate`), and in place on the incoming
    gradient in the backward: only for the
    stacks of :mod:`agents.lower.policies`, where the ReLU's output is the input of the next stacked layer or of
    :class:`ScalarHead`, so the incoming gradient is that matmul's fresh input gradient, which
    nothing else holds. The result equals
    ``torch.relu``'s (-0.0 gives +0.0, an equal value) except for a NaN with the sign bit set,
    which gives 0 (the losses' finiteness checks still see a NaN in the weights or inputs: it
    reaches the outputs through the other units)."""

    @staticmethod
    def forward(ctx: Any, x: th.Tensor) -> th.Tensor:
        it = INT_VIEW[x.dtype]
        if x._is_view() or not x.is_contiguous():
            y = x.view(it).clamp_min(0).view(x.dtype)
        else:
            x.view(it).clamp_min_(0)
            ctx.mark_dirty(x)
            y = x
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> th.Tensor:
        (y,) = ctx.saved_tensors
        it = INT_VIEW[y.dtype]
        g = grad.to(y.dtype).contiguous().view(it)  # overwritten in place: see the class docstring
        return th.ops.aten.threshold_backward.grad_input(g, y.view(it), 0, grad_input=g).view(y.dtype)


def activate(activation: nn.Module, x: th.Tensor) -> th.Tensor:
    """``activation(x)``; a ReLU runs in place on ``x``, a layer's fresh output that nothing else
    holds (autograd saves the ReLU's result, not its input), which saves a full-size buffer. Not on
    a view: autograd would then rebuild the base tensor (a zero fill and a copy) in the backward.
    On 16-bit floats the ReLU is :class:`SignBitReLU`."""
    if type(activation) is nn.ReLU:
        if x.dtype in INT_VIEW:
            return SignBitReLU.apply(x)
        if not x._is_view():
            return th.relu_(x)
    return activation(x)


class ScalarHead(th.autograd.Function):
    """The critics' last layer ``q = w^T h + b`` (out = 1) on reduced-precision activations.

    ``h`` (N, H, B) is bfloat16 and w, b are float32. The weighted sum ``w^T h`` is a bfloat16 matmul
    (float32 accumulation, the result rounded to bfloat16: a relative error of at most 2^-9, the
    order of the rounding already in h's own entries) and the bias is added in float32, so the output
    (N, 1, B) is float32 and a constant part of Q carried by the bias is not rounded. The gradients
    do not depend on that rounding: eq. 15's actor gradient is the same as with a float32 sum. It
    replaces a float32 sum over h cast to float32, three full-size casts per update
    (docs/performance.md). The backward forms ``dq/dh = w dq`` straight
    in h's dtype (a bfloat16 matmul) instead of in float32 followed by a full-size cast."""

    @staticmethod
    def forward(ctx: Any, h: th.Tensor, w: th.Tensor, b: th.Tensor) -> th.Tensor:
        ctx.save_for_backward(h, w)
        return th.bmm(w.transpose(1, 2).to(h.dtype), h).to(w.dtype) + b.unsqueeze(-1)

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor | None, ...]:
        h, w = ctx.saved_tensors
        g = grad.to(h.dtype)                                                     # (N, 1, B)
        grad_h = th.bmm(w.to(h.dtype), g) if ctx.needs_input_grad[0] else None
        grad_w = th.bmm(h, g.transpose(1, 2)).to(w.dtype) if ctx.needs_input_grad[1] else None
        grad_b = grad.sum(-1) if ctx.needs_input_grad[2] else None
        return grad_h, grad_w, grad_b


@th.no_grad()
def clip_grad_norm_per_group(parameters: Any, max_norm: float, eps: float = 1e-6) -> th.Tensor:
    """``clip_grad_norm_`` for each weight set of stacked parameters on its own.

    Every parameter has the group (agent or shared actor) as its first axis; group g's gradient
    norm is taken over all parameters' slices ``[g]`` and scaled to at most ``max_norm``, exactly as
    one ``torch.nn.utils.clip_grad_norm_`` call per agent in a loop would.

    :return: the (G,) norms before clipping.
    """
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return th.zeros(0)
    sq = th.stack([g.pow(2).flatten(1).sum(1) for g in grads]).sum(0)      # (G,)
    norms = sq.sqrt()
    scale = (max_norm / (norms + eps)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return norms


@th.no_grad()
def polyak_update(params: Any, target_params: Any, tau: float) -> None:
    """SB3's ``polyak_update`` (``target <- (1 - tau) target + tau param``) as one fused foreach lerp."""
    targets, sources = list(target_params), list(params)
    if len(targets) != len(sources):
        raise ValueError(f"polyak_update: {len(sources)} parameters but {len(targets)} targets")
    th._foreach_lerp_(targets, sources, tau)


def masked_agent_mean(x: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Per-agent mean over the batch where mask is 1, summed over agents: (B, I) -> ()."""
    return ((x * mask).sum(0) / mask.sum(0).clamp(min=1.0)).sum()
