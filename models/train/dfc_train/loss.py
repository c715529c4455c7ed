"""The DFC loss: BCE(c, l) + lambda (||R*^T R_g - I||_F^2 + ||t* - t_g||^2), lambda = 0.01.

c are the confidences (as logits, for a stable BCE), l the labels [residual under gt < tau],
(R*, t*) the winning hypothesis of deep feature matching (its gradient flows through the weighted
SVD, the principal vector and the feature consistency matrix into the features), t in metres.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

LAMBDA = 0.01


def pose_loss(r: torch.Tensor, t: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """||R^T R_g - I||_F^2 + ||t - t_g||^2 (f64)."""
    gt = gt.to(torch.float64)
    rg, tg = gt[:3, :3], gt[:3, 3]
    d = r.double().T @ rg - torch.eye(3, dtype=torch.float64)
    return (d * d).sum() + ((t.double() - tg) ** 2).sum()


def dfc_loss(logits: torch.Tensor, lab: torch.Tensor, r: torch.Tensor, t: torch.Tensor,
             gt: torch.Tensor, lam: float = LAMBDA) -> tuple[torch.Tensor, dict]:
    """Returns the total loss (f32) and its parts (floats) for logging."""
    bce = F.binary_cross_entropy_with_logits(logits, lab)
    pl = pose_loss(r, t, gt)
    total = bce + lam * pl.float()
    return total, {"bce": float(bce.detach()), "pose": float(pl.detach()), "loss": float(total.detach())}
