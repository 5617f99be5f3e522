"""The paper's training loss: focal loss combined with inverse bin-frequency weights (training side: torch); and,
beyond the paper, terms that teach the bins' logits where inside its bin an angle lies."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from theta_sim.joints import NUM_BINS, bin_centres_deg, bin_edges_deg

FOCAL_GAMMA = 2.0  # Lin et al. (2017)'s default; the paper names focal loss but not its gamma


def inverse_frequency_weights(bins: torch.Tensor, num_bins: int = NUM_BINS) -> torch.Tensor:
    """(15, 10) weights, per joint: 1 / frequency of each bin in ``bins`` (samples, 15), normalised to mean 1 over
    the bins that occur; a bin that never occurs gets the largest weight seen (it has no frequency to invert)."""
    counts = torch.stack([torch.bincount(bins[:, j], minlength=num_bins) for j in range(bins.shape[1])]).float()
    weights = torch.where(counts > 0, counts.sum(dim=1, keepdim=True) / counts.clamp(min=1), torch.zeros(()))
    present = counts > 0
    mean = (weights * present).sum(dim=1, keepdim=True) / present.sum(dim=1, keepdim=True)
    weights = weights / mean
    return torch.where(present, weights, weights.max(dim=1, keepdim=True).values)


def focal_loss(logits: torch.Tensor, bins: torch.Tensor, weights: torch.Tensor | None = None,
               gamma: float = FOCAL_GAMMA) -> torch.Tensor:
    """Mean over samples and joints of -w (1 - p)^gamma log p of the true bin; logits (B, 15, 10), bins (B, 15)."""
    log_p = F.log_softmax(logits, dim=-1).gather(-1, bins.unsqueeze(-1)).squeeze(-1)
    loss = -((1 - log_p.exp()) ** gamma) * log_p
    if weights is not None:
        loss = loss * weights.gather(1, bins.T).T  # the weight of each sample's true bin, per joint
    return loss.mean()


def expected_angle_loss(logits: torch.Tensor, angles: torch.Tensor, temperature: float) -> torch.Tensor:
    """Mean |expected angle - true angle| in bin widths, the expected angle being the one inference reports (softmax
    at ``temperature`` over the bin centres): beyond the paper, it teaches the logits to place the angle inside its
    bin, where the focal loss only names the bin."""
    centres = torch.as_tensor(bin_centres_deg(), dtype=logits.dtype)
    width = float(bin_edges_deg()[1] - bin_edges_deg()[0])
    expected = F.softmax(logits / temperature, dim=-1) @ centres
    return ((expected - angles).abs() / width).mean()


def two_hot(angles: torch.Tensor) -> torch.Tensor:
    """(..., 15) interior degrees -> (..., 15, 10) targets over the bins: each angle split between the two bin
    centres around it, so that the targets' expected value over the centres is the angle (angles outside the
    outermost centres, 94.5 and 175.5 deg, go wholly to the end bin). A two-hot encoding, as DreamerV3 (Hafner et
    al. 2023, "Mastering Diverse Domains through World Models") regresses rewards and values through a categorical
    output."""
    centres = torch.as_tensor(bin_centres_deg(), dtype=angles.dtype)
    step = centres[1] - centres[0]
    position = ((angles.clamp(centres[0], centres[-1]) - centres[0]) / step)  # 0 .. 9, in bins
    lower = position.floor().clamp(max=len(centres) - 2)
    upper_share = position - lower
    targets = torch.zeros(*angles.shape, len(centres), dtype=angles.dtype)
    targets.scatter_(-1, lower.long().unsqueeze(-1), (1 - upper_share).unsqueeze(-1))
    targets.scatter_add_(-1, (lower.long() + 1).unsqueeze(-1), upper_share.unsqueeze(-1))
    return targets


def two_hot_loss(logits: torch.Tensor, angles: torch.Tensor, bins: torch.Tensor, weights: torch.Tensor | None,
                 temperature: float) -> torch.Tensor:
    """Mean over samples and joints of w x the cross-entropy from the two-hot targets of ``angles`` (B, 15) to the
    softmax of ``logits`` (B, 15, 10) at ``temperature``, w the inverse-frequency weight of the true bin ``bins``.
    Beyond the paper, in place of the focal loss: a hard bin as target pulls every angle of a bin to its centre,
    and the softmax at inference's temperature that matches these targets has the true angle as its expected value,
    while its most likely bin is still the true one (the nearer centre holds the larger share)."""
    log_p = F.log_softmax(logits / temperature, dim=-1)
    loss = -(two_hot(angles) * log_p).sum(-1)
    if weights is not None:
        loss = loss * weights.gather(1, bins.T).T
    return loss.mean()


def distillation_loss(logits: torch.Tensor, teacher_logits: torch.Tensor, temperature: float) -> torch.Tensor:
    """Mean over samples and joints of T^2 x KL(teacher || student) between the softmaxes of ``teacher_logits`` and
    ``logits`` (B, 15, 10) at ``temperature`` (Hinton, Vinyals and Dean 2015, "Distilling the Knowledge in a Neural
    Network", Sec. 2: the T^2 keeps the soft targets' gradients on the scale of the hard ones' as T changes)."""
    teacher = F.softmax(teacher_logits / temperature, dim=-1)
    log_student = F.log_softmax(logits / temperature, dim=-1)
    return temperature ** 2 * (teacher * (teacher.clamp_min(1e-12).log() - log_student)).sum(-1).mean()
