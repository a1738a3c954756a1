"""The pieces of :class:`csd.learn.skill_ppo.SkillPPO`'s fast learning path: the same maths as rsl-rl's PPO update and
the stock encoder update, with no host synchronisation inside the epoch loop.

Why it is faster: at the paper's settings (15 epochs × 4 mini-batches) the stock updates are bound by
kernel launches and host round trips (``.item()`` per mini-batch, the adaptive learning rate decided on
the host, Adam's per-parameter loops), not by arithmetic. Here

* the adaptive learning rate is a device tensor updated by :func:`adaptive_learning_rate`, read by a
  fused Adam (:func:`fused_adam`) that takes it as a tensor;
* one optimisation step on a mini-batch is a :class:`MiniBatchStep`: on CUDA it is captured once as a
  CUDA graph and replayed, its input a static buffer filled by one ``index_select`` per mini-batch;
* losses are summed on the device and read once, at the end of the update;
* the MLPs' ``Linear`` layers run through :func:`csd.learn.mlp.mlp_forward`, whose backward takes the bias gradient
  (the column sums of the output gradient) as a matrix-vector product instead of autograd's
  ``sum(0)``: at thousands of worlds that reduction was the update's top kernel, far slower than
  reading the gradient once (docs/PERFORMANCE.md).

PyTorch's rules for CUDA graphs that this relies on: static shapes (one graph per mini-batch size),
no host synchronisation and no random draws inside the captured step (the permutations are drawn
outside it), capturable optimisers, a few warm-up steps on a side stream before the capture. The
warm-up steps are real optimiser steps, so the state they touch (parameters, optimiser moments, the
learning rate, the loss sums) is saved before and put back after them.
"""

from __future__ import annotations

import warnings

from collections.abc import Callable, Iterable, Sequence

import torch
from torch import nn

LR_MIN = 1e-5
"""rsl-rl's floor on the adaptive learning rate."""
LR_MAX = 1e-2
"""rsl-rl's ceiling on the adaptive learning rate."""
WARMUP_STEPS = 3
"""Eager steps on a side stream before a capture (PyTorch's recipe), so lazily built state exists."""


def adaptive_learning_rate(lr: torch.Tensor, kl: torch.Tensor, desired_kl: float) -> torch.Tensor:
    """rsl-rl's adaptive schedule on the device: the next learning rate given one mini-batch's mean KL.

    ``lr / 1.5`` (floored at 1e-5) where ``kl > 2·desired_kl``, ``lr · 1.5`` (capped at 1e-2) where
    ``0 < kl < desired_kl / 2``, ``lr`` otherwise. ``lr`` and ``kl`` are float tensors of one shape
    (a scalar in use); the result is a new tensor of that shape.
    """
    down = torch.clamp(lr / 1.5, min=LR_MIN)
    up = torch.clamp(lr * 1.5, max=LR_MAX)
    raise_lr = (kl < desired_kl / 2.0) & (kl > 0.0)
    return torch.where(kl > desired_kl * 2.0, down, torch.where(raise_lr, up, lr))


def fused_adam(params: Iterable[nn.Parameter], lr: float | torch.Tensor, capturable: bool,
               like: torch.optim.Adam | None = None) -> torch.optim.Adam:
    """A fused Adam over ``params``; ``capturable`` (CUDA only) lets its step be captured in a CUDA graph.

    ``lr`` may be a float32 scalar tensor on the parameters' device (the fused CUDA kernel reads it
    there); the other hyper-parameters (betas, eps, weight decay, AMSGrad) are those of ``like``'s
    first group when given, else Adam's defaults.
    """
    group = like.param_groups[0] if like is not None else {}
    kwargs = {k: group[k] for k in ("betas", "eps", "weight_decay", "amsgrad") if k in group}
    return torch.optim.Adam(list(params), lr=lr, fused=True, capturable=capturable, **kwargs)


def plain_optimizer_state(state_dict: dict) -> dict:
    """An Adam state dict in the layout the stock (unfused) Adam writes, so checkpoints do not depend on
    the path: float learning rates, ``fused``/``capturable``/``foreach`` off, ``step`` counters on the
    CPU. The input is not modified."""
    groups = []
    for group in state_dict["param_groups"]:
        lr = group["lr"]
        groups.append(group | {"lr": float(lr) if isinstance(lr, torch.Tensor) else lr,
                               "fused": None, "capturable": False, "foreach": None})
    state = {}
    for key, entry in state_dict["state"].items():
        entry = dict(entry)
        if isinstance(entry.get("step"), torch.Tensor):
            entry["step"] = entry["step"].detach().to("cpu", torch.float32)
        state[key] = entry
    return {"state": state, "param_groups": groups}


def make_fused(optimizer: torch.optim.Adam, capturable: bool, lr: torch.Tensor | None = None) -> None:
    """Put an Adam that just loaded a (plain) state dict back into :func:`fused_adam`'s settings, in place.

    ``lr``, when given, replaces every group's learning rate (pass the tensor the fast path updates;
    None keeps the loaded rates); ``step`` counters move to their parameter's device as float32, where
    the fused kernel reads them.
    """
    for group in optimizer.param_groups:
        group.update(fused=True, capturable=capturable, foreach=None)
        if lr is not None:
            group["lr"] = lr
        for p in group["params"]:
            entry = optimizer.state.get(p, {})
            if isinstance(entry.get("step"), torch.Tensor):
                entry["step"] = entry["step"].to(p.device, torch.float32)


class MiniBatchStep:
    """One optimisation step on a mini-batch of rows of a ``(B, F)`` float tensor, eager or as a CUDA graph.

    ``step(batch)`` computes the losses, steps ``optimizers`` and accumulates its logs into tensors of
    ``buffers``; it must be free of host synchronisation and random draws, take every mini-batch input
    from ``batch`` (``(b, F)``), and keep its outputs in tensors it updates in place.

    Args:
        step: the step, as above.
        parameters: every parameter ``step`` changes (saved around the warm-up).
        optimizers: the Adam optimisers ``step`` steps (their state is saved around the warm-up, their
            gradients are released before the capture).
        buffers: other tensors ``step`` changes in place (learning rate, loss sums).
        graph: capture and replay on CUDA (ignored elsewhere).
    """

    def __init__(self, step: Callable[[torch.Tensor], None], parameters: Sequence[torch.Tensor],
                 optimizers: Sequence[torch.optim.Optimizer], buffers: Sequence[torch.Tensor], graph: bool) -> None:
        self.step = step
        self.parameters = list(parameters)
        self.optimizers = list(optimizers)
        self.buffers = list(buffers)
        self.graph = graph
        # Per (mini-batch size, width): the captured graph and its static input (b, F).
        self._graphs: dict[tuple[int, int], tuple[torch.cuda.CUDAGraph, torch.Tensor]] = {}
        # Every warm-up and capture of this step runs on this one stream (made at the first capture).
        self._stream: torch.cuda.Stream | None = None

    def __call__(self, data: torch.Tensor, index: torch.Tensor) -> None:
        """One step on ``data[index]``: ``data`` float (B, F), ``index`` int64 (b,) on the same device."""
        if not (self.graph and data.is_cuda):
            self.step(data.index_select(0, index))
            return
        key = (index.shape[0], data.shape[1])
        if key not in self._graphs:
            captured = self._capture(data.index_select(0, index))
            if captured is None:
                self.step(data.index_select(0, index))
                return
            self._graphs[key] = captured
        graph, static = self._graphs[key]
        torch.index_select(data, 0, index, out=static)
        graph.replay()

    def reset(self) -> None:
        """Forget the captured graphs (after the tensors they read were replaced, e.g. by a checkpoint load)."""
        self._graphs.clear()

    @property
    def graphed(self) -> bool:
        """Whether the steps run so far replay as CUDA graphs (False before the first CUDA step)."""
        return self.graph and bool(self._graphs)

    def _capture(self, static: torch.Tensor) -> tuple[torch.cuda.CUDAGraph, torch.Tensor] | None:
        """Warm up, capture and restore; ``None`` (and eager steps from then on, with a warning) if the
        step cannot be captured, so a model that breaks a graph rule still trains, only slower.

        All warm-ups and captures of this step share one side stream: autograd runs a parameter's
        gradient accumulation on the stream its accumulator was created on, and an accumulator outlives
        the step while any tensor of its forward does (rsl-rl's actor keeps its last distribution, whose
        mean carries the forward graph). So an accumulator made while capturing one mini-batch size and
        fed while warming up the next on a new stream is a cross-stream dependency (on a GPU, torch
        warns "The AccumulateGrad node's stream does not match ...").
        """
        restore = self._save_state()
        device = static.device
        caller = torch.cuda.current_stream(device)
        if self._stream is None:
            self._stream = torch.cuda.Stream(device=device)
        side = self._stream
        try:
            side.wait_stream(caller)
            with torch.cuda.stream(side):
                for _ in range(WARMUP_STEPS):
                    self.step(static)
                for optimizer in self.optimizers:
                    optimizer.zero_grad(set_to_none=True)
                graph = torch.cuda.CUDAGraph()
                with torch.cuda.graph(graph, stream=side):
                    self.step(static)
            caller.wait_stream(side)
        except RuntimeError as e:
            torch.cuda.set_stream(caller)
            torch.cuda.synchronize(device)
            _end_generator_capture(device)
            restore()
            self.graph = False
            warnings.warn(f"mini-batch step could not be captured as a CUDA graph, running it eagerly: {e}",
                          RuntimeWarning, stacklevel=3)
            return None
        restore()
        return graph, static

    def _save_state(self) -> Callable[[], None]:
        """Copies of what the warm-up changes, and the function that writes them back in place.

        Optimiser state that does not exist yet is created by the warm-up; writing zeros into it is
        Adam's own initial state (step 0, zero moments), so the first real step is an exact first step.
        """
        tensors = [*self.parameters, *self.buffers]
        saved = [t.detach().clone() for t in tensors]
        saved_opt = [
            {p: {k: v.clone() for k, v in optimizer.state[p].items() if isinstance(v, torch.Tensor)}
             for group in optimizer.param_groups for p in group["params"] if p in optimizer.state}
            for optimizer in self.optimizers
        ]

        @torch.no_grad()
        def restore() -> None:
            for t, value in zip(tensors, saved, strict=True):
                t.copy_(value)
            for optimizer, before in zip(self.optimizers, saved_opt, strict=True):
                for group in optimizer.param_groups:
                    for p in group["params"]:
                        for k, v in optimizer.state.get(p, {}).items():
                            if not isinstance(v, torch.Tensor):
                                continue
                            if p in before:
                                v.copy_(before[p][k])
                            else:
                                v.zero_()

        return restore


def _end_generator_capture(device: torch.device) -> None:
    """Take the CUDA random generator out of capture mode after a capture that failed.

    ``capture_end`` raises before the generator's capture epilogue, which leaves the generator
    "capturing": every later random draw outside a graph (the policy's action noise) would raise
    "Offset increment outside graph capture". A complete capture of one trivial kernel runs the
    prologue and the epilogue again on the same generator state.
    """
    x = torch.zeros(1, device=device)
    side = torch.cuda.Stream(device=device)
    side.wait_stream(torch.cuda.current_stream(device))
    with torch.cuda.stream(side):
        with torch.cuda.graph(torch.cuda.CUDAGraph(), stream=side):
            x.add_(1.0)
    torch.cuda.current_stream(device).wait_stream(side)
