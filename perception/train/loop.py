"""Training the CenterNet on crops of the training set, for a wall-clock budget.

Losses are CenterNet's, with objectness and class apart: the penalty-reduced focal loss on the
objectness heatmap (every crop), cross-entropy of the class logits near each vehicle's centre
(only crops whose labels know the class: renders, not a real set's "vehicle"), and L1 on the
log size and centre offset at the centre cells, each divided by the number of vehicles.
Heatmap cells marked -1 (a vehicle the crop cuts: ``perception.train.dataset``) are ignored.
AdamW with a short warm-up and a cosine decay over the budget (not over a step count: how
many steps fit depends on the machine). Batches are prepared in a second thread while the
network trains on the previous one; tensors are channels-last, faster on CPU.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import torch

from perception.train.dataset import AugmentParams, Sample, make_batch
from perception.train.network import CenterNet

FOCAL_ALPHA, FOCAL_BETA = 2.0, 4.0  # CenterNet's exponents
SIZE_WEIGHT, OFFSET_WEIGHT, CLASS_WEIGHT = 1.0, 1.0, 1.0
CLASS_CELL_HEAT = 0.5  # cells this near a centre (heatmap value) are taught its class


@dataclass(frozen=True)
class TrainParams:
    """Budget (s of wall clock), batch (crops), learning rate and its warm-up (steps)."""

    budget_s: float = 600.0
    start_s: float = 0.0  # of the budget already spent (an interrupted run resumed)
    checkpoint_every_s: float = 60.0
    batch_size: int = 16
    learning_rate: float = 3e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 50
    threads: int = 2
    augment: AugmentParams = field(default_factory=AugmentParams)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.budget_s) and self.budget_s > 0.0):
            raise ValueError(f"train budget_s must be positive, got {self.budget_s!r}")
        if not 0.0 <= self.start_s < self.budget_s:
            raise ValueError(f"train start_s must be in [0, budget_s), got {self.start_s!r}")
        if not self.checkpoint_every_s > 0.0:
            raise ValueError(f"train checkpoint_every_s must be positive, "
                             f"got {self.checkpoint_every_s!r}")
        for name in ("batch_size", "warmup_steps", "threads"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"train {name} must be an int >= 1, got {value!r}")
        if not 0.0 < self.learning_rate < 1.0:
            raise ValueError(f"train learning_rate must be in (0, 1), got {self.learning_rate!r}")


@dataclass(frozen=True)
class TrainStats:
    """Of this call: steps, crops and seconds; ``schedule_s``: where the budget stands."""

    steps: int
    crops: int
    seconds: float
    final_loss: float
    schedule_s: float


def focal_loss(logits: torch.Tensor, heat: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss, summed per sample ``(B,)``; cells where
    ``heat`` is negative count for nothing."""
    p = torch.sigmoid(logits)
    pos = (heat >= 1.0).to(p.dtype)
    neg_weight = torch.where(heat >= 0.0, (1 - heat.clamp(min=0.0)) ** FOCAL_BETA, 0.0)
    log_p, log_not_p = torch.nn.functional.logsigmoid(logits), torch.nn.functional.logsigmoid(
        -logits)
    return -(pos * (1 - p) ** FOCAL_ALPHA * log_p
             + (1 - pos) * neg_weight * p ** FOCAL_ALPHA * log_not_p).flatten(1).sum(dim=1)


def centernet_loss(out: torch.Tensor, heat: torch.Tensor, reg: torch.Tensor,
                   mask: torch.Tensor, agnostic: torch.Tensor | None = None) -> torch.Tensor:
    """The batch's loss from the network's ``(B, 1 + nc + 4, h, w)`` output and per-class
    heatmaps ``heat`` ``(B, nc, h, w)``; ``agnostic`` crops ``(B,)`` (a real set's
    "vehicle" may be any class) train objectness and boxes, never the class."""
    nc = heat.shape[1]
    objectness = heat.amax(dim=1, keepdim=True)
    focal = focal_loss(out[:, :1], objectness).sum()
    near = objectness[:, 0] >= CLASS_CELL_HEAT
    if agnostic is not None:
        near = near & ~agnostic.view(-1, 1, 1)
    cross_entropy = torch.nn.functional.cross_entropy(out[:, 1:1 + nc], heat.argmax(dim=1),
                                                      reduction="none")
    classes = (cross_entropy * objectness[:, 0] * near).sum()
    n = mask.sum().clamp(min=1.0)
    m = mask.unsqueeze(1)
    l1 = (out[:, 1 + nc:] - reg).abs() * m
    return (focal + CLASS_WEIGHT * classes + SIZE_WEIGHT * l1[:, :2].sum()
            + OFFSET_WEIGHT * l1[:, 2:].sum()) / n


def train(net: CenterNet, pools: list[tuple[list[Sample], float]], params: TrainParams,
          rng: np.random.Generator, clock: Callable[[], float],
          checkpoint: Callable[[TrainStats, dict], None] | None = None,
          optimizer_state: dict | None = None, log: Callable[[str], None] = print
          ) -> TrainStats:
    """Train ``net`` in place until the budget of ``clock`` seconds is spent, on crops of
    ``pools`` of samples drawn by their shares (``perception.train.dataset.make_batch``).

    Every ``checkpoint_every_s`` and at the end, ``checkpoint(stats, optimizer_state)`` is
    called (to save them: a run killed half-way resumes with ``start_s`` and the state).
    """
    torch.set_num_threads(params.threads)
    torch.manual_seed(int(rng.integers(2**31)))
    net.to(memory_format=torch.channels_last)  # faster convolutions on CPU
    opt = torch.optim.AdamW(net.parameters(), lr=params.learning_rate,
                            weight_decay=params.weight_decay)
    if optimizer_state is not None:
        opt.load_state_dict(optimizer_state)
    nc = net.num_classes

    def batch(seed: int):
        return make_batch(np.random.default_rng(seed), pools, params.batch_size, nc,
                          params.augment)

    def stats() -> TrainStats:
        spent = clock() - start
        return TrainStats(step, step * params.batch_size, spent, loss_avg,
                          min(params.start_s + spent, params.budget_s))

    net.train()
    start = last_saved = clock()
    step, loss_avg = 0, float("nan")
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending = pool.submit(batch, int(rng.integers(2**63)))
        while (schedule := params.start_s + clock() - start) < params.budget_s:
            images, heat, reg, mask, agnostic = pending.result()
            pending = pool.submit(batch, int(rng.integers(2**63)))
            warm = min(1.0, (step + 1) / params.warmup_steps)
            cosine = 0.5 * (1.0 + math.cos(math.pi * schedule / params.budget_s))
            for group in opt.param_groups:
                group["lr"] = params.learning_rate * warm * max(cosine, 0.02)
            out = net(torch.from_numpy(images).contiguous(memory_format=torch.channels_last))
            loss = centernet_loss(out, torch.from_numpy(heat), torch.from_numpy(reg),
                                  torch.from_numpy(mask), torch.from_numpy(agnostic))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            value = float(loss.detach())
            loss_avg = value if step == 0 else 0.95 * loss_avg + 0.05 * value
            step += 1
            if step % 50 == 0:
                log(f"step {step}  {schedule:6.0f} s of {params.budget_s:.0f}  "
                    f"loss {loss_avg:.3f}")
            if checkpoint is not None and clock() - last_saved >= params.checkpoint_every_s:
                checkpoint(stats(), opt.state_dict())
                last_saved = clock()
        pending.cancel()
    net.eval()
    final = stats()
    if checkpoint is not None:
        checkpoint(final, opt.state_dict())
    return final
