"""The per-iteration episode statistics the training runner logs, reduced on the device."""

from __future__ import annotations

import collections
import math

import torch

from train.run_dir import log_tag


class EpisodeStats:
    """Per-iteration reduction of ``extras["log"]``, on the device until read.

    Scalar entries are the env's means over the worlds whose episode ended at that step (0 where none
    did), so they are averaged weighted by the number of such worlds; ``*_max`` entries keep the max;
    tensor entries are averaged over their elements.

    The scalar entries of a step are stacked and reduced as one vector: this runs once per env step, and
    per-entry arithmetic there would be a few small kernel launches per entry (about 60 a step for the
    ANYmal env's log), which on a GPU cost more than the env's own stages.
    """

    def __init__(self) -> None:
        # Per tuple of scalar keys: (weighted sums (K,), number of ended worlds ()).
        self._scalars: dict[tuple[str, ...], tuple[torch.Tensor, torch.Tensor]] = {}
        self._sums: dict[str, torch.Tensor] = {}
        self._counts: dict[str, torch.Tensor] = {}

    def add(self, log: dict, dones: torch.Tensor) -> None:
        finished = (dones > 0).sum().float()
        scalars = {}
        for key, value in log.items():
            if not (isinstance(value, torch.Tensor) and value.dtype == torch.float32 and value.device == dones.device):
                value = torch.as_tensor(value, dtype=torch.float32, device=dones.device)
            if key.endswith("_max"):
                total = torch.where(finished > 0, value.max(), value.new_full((), -math.inf))
                previous = self._sums.get(key)
                self._sums[key] = total if previous is None else torch.maximum(previous, total)
                self._counts[key] = self._counts.get(key, 0.0) + finished
            elif value.ndim == 0:
                scalars[key] = value
            else:
                self._sums[key] = self._sums.get(key, 0.0) + value.sum()
                # A fill on the device: a host scalar copied in would be a synchronising copy per step.
                self._counts[key] = self._counts.get(key, 0.0) + torch.full((), float(value.numel()), device=dones.device)
        if scalars:
            keys = tuple(scalars)
            weighted = torch.stack(list(scalars.values())) * finished
            previous = self._scalars.get(keys)
            self._scalars[keys] = (weighted, finished) if previous is None else (previous[0] + weighted, previous[1] + finished)

    def means(self) -> dict[str, float]:
        out, totals, counts = {}, collections.defaultdict(float), collections.defaultdict(float)
        for keys, (sums, count) in self._scalars.items():
            count = float(count)
            for key, value in zip(keys, sums.tolist()):
                totals[key] += value
                counts[key] += count
        for key, count in counts.items():
            if count > 0:
                out[log_tag(key)] = totals[key] / count
        for key, total in self._sums.items():
            count = float(self._counts[key])
            if count > 0:
                out[log_tag(key)] = float(total) if key.endswith("_max") else float(total) / count
        return out

