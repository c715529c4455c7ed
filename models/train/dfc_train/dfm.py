"""Deep feature matching: the DFC back end on learned features (the PyTorch reference).

The same steps as dfc-core's learning-free solver (`crates/dfc-core/src/solver/consistency.rs`),
with the network's features in place of spatial compatibility, so that Rust can run it on the
ONNX outputs and agree with this file (the parity test, `models/golden/`):

1. Seeds: the top `num_seeds` (200) correspondences by confidence, one shot (no NMS), ties to
   the lower index (a stable descending sort).
2. Per seed s: its `k` (40) nearest correspondences in feature space, the seed itself excluded,
   by d2_sj = 2 - 2 f_s . f_j (the squared distance of unit rows), ties to the lower index.
   The local set is [s, then the k neighbours in ascending index order] (as in Rust).
3. The feature consistency matrix of the local set, e_ab = max(0, 1 - (2 - 2 f_a . f_b) / sigma^2)
   for a != b, and e_aa = 0 (the diagonal is left at 0, as in Rust's spatial matrix).
4. Weights: its principal vector, by power iteration from the uniform vector (f32, at most 20
   iterations, stopping once the vector moves by less than 1e-6 in L1; Rust's
   `principal_vector`), or ("eigh") the exact leading eigenvector of a symmetric eigensolver.
5. A weighted Procrustes (SVD, f64, reflection fixed by det) per seed: the hypotheses.
6. Verification: the hypothesis with the most correspondences with ||R x + t - y|| < tau
   (residuals in f32) wins; ties to the larger truncated score sum(1 - r^2 / tau^2), then to the
   earlier seed.

Everything is differentiable except the choices (seeds, neighbours, the winner).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class DfmParams:
    num_seeds: int = 200
    k: int = 40
    #: Feature-space sigma: e = max(0, 1 - d^2 / sigma^2) with d^2 in [0, 4] for unit features.
    sigma: float = 1.0
    #: "power" (Rust's power iteration) or "eigh" (exact eigenvector).
    weights: str = "power"
    power_iterations: int = 20
    power_tol: float = 1e-6


def weighted_procrustes(x: torch.Tensor, y: torch.Tensor, w: torch.Tensor):
    """Batched weighted Kabsch: x, y [S, M, 3], w [S, M] -> R [S, 3, 3], t [S, 3] minimising
    sum_i w_i ||R x_i + t - y_i||^2. Differentiable (torch.linalg.svd), computed in float64."""
    x = x.double()
    y = y.double()
    w = w.double()
    wsum = w.sum(dim=1, keepdim=True).clamp_min(1e-12)
    wn = (w / wsum).unsqueeze(-1)  # [S, M, 1]
    cx = (wn * x).sum(dim=1)  # [S, 3]
    cy = (wn * y).sum(dim=1)
    dx = x - cx.unsqueeze(1)
    dy = y - cy.unsqueeze(1)
    h = (dx * wn).transpose(1, 2) @ dy  # [S, 3, 3] = sum w dx dy^T
    u, _, vh = torch.linalg.svd(h)
    v = vh.transpose(1, 2)
    det = torch.det(v @ u.transpose(1, 2))
    d = torch.where(det < 0, -torch.ones_like(det), torch.ones_like(det))
    diag = torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1)
    r = v @ torch.diag_embed(diag) @ u.transpose(1, 2)
    t = cy - (r @ cx.unsqueeze(-1)).squeeze(-1)
    return r, t


def principal_vector_power(m: torch.Tensor, iterations: int = 20, tol: float = 1e-6) -> torch.Tensor:
    """Batched power iteration [S, n, n] -> [S, n], as Rust's `principal_vector` (f32, from the
    uniform vector, per-matrix early stop once the L1 change is below tol, zero norm stops)."""
    m = m.float()
    s, n, _ = m.shape
    v = torch.full((s, n), 1.0 / (n ** 0.5), dtype=m.dtype, device=m.device)
    active = torch.ones(s, dtype=torch.bool, device=m.device)
    for _ in range(iterations):
        nxt = (m @ v.unsqueeze(-1)).squeeze(-1)
        norm = nxt.norm(dim=1, keepdim=True)
        ok = (norm.squeeze(1) > 0) & active
        nv = nxt / norm.clamp_min(1e-30)
        delta = (v - nv).abs().sum(dim=1)
        v = torch.where(ok.unsqueeze(1), nv, v)
        active = ok & ~(delta < tol)
        if not bool(active.any()):
            break
    return v


def principal_vector_eigh(m: torch.Tensor) -> torch.Tensor:
    """Leading eigenvector of each symmetric [S, n, n] matrix, sign chosen with a positive sum."""
    _, vecs = torch.linalg.eigh(m.double())
    v = vecs[..., -1]
    sign = torch.where(v.sum(dim=1, keepdim=True) < 0, -1.0, 1.0).to(v.dtype)
    return (v * sign).to(m.dtype)


def select_seeds(conf: torch.Tensor, num_seeds: int) -> torch.Tensor:
    """Indices of the top num_seeds confidences, best first, ties to the lower index."""
    order = torch.sort(conf.detach(), descending=True, stable=True).indices
    return order[: min(num_seeds, conf.shape[0])]


def feature_neighbours(feats: torch.Tensor, seeds: torch.Tensor, k: int) -> torch.Tensor:
    """[S, k+1] local sets: the seed, then its k nearest others in feature space by index."""
    f = feats.detach().float()
    d2 = 2.0 - 2.0 * (f[seeds] @ f.T)  # [S, N]
    d2[torch.arange(seeds.shape[0]), seeds] = float("inf")
    k = min(k, f.shape[0] - 1)
    nb = torch.sort(d2, dim=1, stable=True).indices[:, :k]
    nb = torch.sort(nb, dim=1).values
    return torch.cat([seeds.unsqueeze(1), nb], dim=1)


def consistency_matrix(feats: torch.Tensor, local: torch.Tensor, sigma: float) -> torch.Tensor:
    """e_ab = max(0, 1 - (2 - 2 f_a . f_b) / sigma^2), zero diagonal: [S, M, M]."""
    f = feats[local]  # [S, M, D]
    d2 = 2.0 - 2.0 * (f @ f.transpose(1, 2))
    e = torch.clamp(1.0 - d2 / (sigma * sigma), min=0.0)
    eye = torch.eye(e.shape[1], dtype=torch.bool, device=e.device)
    return e.masked_fill(eye, 0.0)


def count_inliers(corr: torch.Tensor, r: torch.Tensor, t: torch.Tensor, tau_m: float):
    """Per hypothesis: inlier count and truncated score, residuals in f32 (as Rust)."""
    x = corr[:, :3].float()
    y = corr[:, 3:].float()
    rf = r.detach().float()
    tf = t.detach().float()
    pred = torch.einsum("sij,nj->sni", rf, x) + tf.unsqueeze(1)
    r2 = ((pred - y.unsqueeze(0)) ** 2).sum(dim=-1)  # [S, N]
    tau2 = float(tau_m) ** 2
    inl = r2 < tau2
    counts = inl.sum(dim=1)
    scores = torch.where(inl, 1.0 - r2.double() / tau2, torch.zeros_like(r2, dtype=torch.float64)).sum(dim=1)
    return counts, scores


def choose(counts: torch.Tensor, scores: torch.Tensor) -> int:
    """Most inliers, then the larger score, then the earlier seed."""
    best = 0
    for i in range(1, counts.shape[0]):
        c, bc = int(counts[i]), int(counts[best])
        if c > bc or (c == bc and float(scores[i]) > float(scores[best])):
            best = i
    return best


def dfm(corr: torch.Tensor, feats: torch.Tensor, conf: torch.Tensor, tau_m: float,
        p: DfmParams | None = None) -> dict:
    """Runs deep feature matching on one pair: corr [N, 6] metres, feats [N, D] unit rows,
    conf [N]. Returns a dict of seeds, local sets, weights, per-seed R/t, counts, scores, the
    winner's index `best` and its 4x4 `target_from_source` (f64; R/t keep their gradients)."""
    p = p or DfmParams()
    seeds = select_seeds(conf, p.num_seeds)
    local = feature_neighbours(feats, seeds, p.k)
    e = consistency_matrix(feats, local, p.sigma)
    if p.weights == "power":
        w = principal_vector_power(e, p.power_iterations, p.power_tol)
    elif p.weights == "eigh":
        w = principal_vector_eigh(e)
    else:
        raise ValueError(f"unknown weights {p.weights!r}")
    r, t = weighted_procrustes(corr[local, :3], corr[local, 3:], w)
    counts, scores = count_inliers(corr, r, t, tau_m)
    best = choose(counts, scores)
    tfm = torch.eye(4, dtype=torch.float64)
    tfm[:3, :3] = r[best].detach()
    tfm[:3, 3] = t[best].detach()
    return {"seeds": seeds, "local": local, "weights": w, "R": r, "t": t, "counts": counts,
            "scores": scores, "best": best, "target_from_source": tfm}
