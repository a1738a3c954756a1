"""The MLPs' forward pass of the updates (φ, the actor and the critic), with a bias gradient that is a
matrix-vector product instead of autograd's column sum."""

from __future__ import annotations

import torch
from torch import nn


class _Linear(torch.autograd.Function):
    """``x @ Wᵀ + b`` on a (B, in) batch of ``blocks`` equal blocks of rows, whose bias gradient is a
    matrix-vector product (``gradᵀ · 1``, cuBLAS gemv) of the blocks' gradients added row by row, not
    autograd's ``grad.sum(0)``.

    The same maths as ``nn.functional.linear``; only the order of the bias gradient's floating-point sum
    differs. Rows of different blocks that are exact negatives of each other add up to exactly 0 before
    the sum (see :func:`mlp_forward`).
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, blocks: int) -> torch.Tensor:
        ctx.save_for_backward(x, weight)
        ctx.blocks = blocks
        return torch.addmm(bias, x, weight.t())

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor, None]:
        x, weight = ctx.saved_tensors
        k = ctx.blocks
        rows, width = grad.shape
        grad_x = grad @ weight if ctx.needs_input_grad[0] else None
        paired = grad if k == 1 else grad.reshape(k, rows // k, width).sum(0)
        grad_bias = torch.mv(paired.t(), paired.new_ones(rows // k))
        return grad_x, grad.t() @ x, grad_bias, None


def mlp_forward(mlp: nn.Sequential, x: torch.Tensor, blocks: int = 1) -> torch.Tensor:
    """``mlp(x)`` for a sequential MLP (rsl-rl's ``MLP``) on a (B, in) batch, its biased ``nn.Linear``
    layers run as :class:`_Linear`; other layers run as they are.

    ``blocks``: B is that many equal blocks of rows. The bias gradients add row i of every block first,
    then sum, so a pair of rows that are exact negatives contributes exactly 0. Δφ = φ(s′) − φ(s) on
    ``cat(s, s′)`` (``blocks=2``) makes such pairs: at its output layer for every transition (the output
    bias cancels in Δφ), and at every layer for a transition that leaves each ReLU on the same side at
    both ends. Summed in one pass, those zeros come out as rounding noise, which Adam scales up to steps
    of about the learning rate.
    """
    if blocks < 1 or x.shape[0] % blocks:
        raise ValueError(f"mlp_forward: a batch of {x.shape[0]} rows is not {blocks} equal blocks")
    for layer in mlp:
        if type(layer) is nn.Linear and layer.bias is not None:
            x = _Linear.apply(x, layer.weight, layer.bias, blocks)
        else:
            x = layer(x)
    return x
