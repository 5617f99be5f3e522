"""The paper's training loss: focal loss combined with inverse bin-frequency weights (training side: torch)."""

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
