"""The multiscale graph feature merging network of DFC and its confidence head.

Input: N correspondences (x_i, y_i) in metres, as a [B, N, 6] tensor (source xyz, target xyz),
and the inlier threshold tau in metres. Output: L2-normalised features [B, N, 256] and a
confidence (sigmoid) per correspondence [B, N]; the logits are returned too, for the loss.

Stages (choices where the paper is vague are in `ARCHITECTURE.md` (section "The learned DFC network")):

1. Normalisation per pair, inside the network (so Rust passes raw metres):
   x' = (x - mean(x)) / tau, y' = (y - mean(y)) / tau, m_i = (x'_i, y'_i) in R^6.
2. kNN graph in that 6-D space: the K nearest m_j of each m_i (itself included, as first),
   by squared Euclidean distance, built inside the graph with `topk` (exported too).
3. Edge features (m_i, m_j - m_i), 12 channels, [B, 12, N, K]; the graph layer: a 1x1 conv to
   64 + BN + ReLU on every edge (edge convolution).
4. Multiscale merging block, three scale layers of two (1x1 conv + BN + ReLU) each, 64, 64 and
   128 channels. Scales 1 and 2 see all K neighbours; between scales 2 and 3 the neighbour axis is
   strided by 2 (`stride_axis="neighbour"`): scale 3 sees the K/2 nearest neighbours only (a
   neighbourhood of half the size: the finer scale). Each scale is max-pooled over its
   neighbours back to one vector per point (the "upsampling back" to N points), the three are
   concatenated (64 + 64 + 128 = 256) and merged by a 1x1 conv to 256 + BN + ReLU: F_M.
   `stride_axis="point"` is the other reading (stride over the correspondence axis, nearest
   upsampling back); it depends on the order of the correspondences and is kept only so that
   this can be measured (see tests and notes).
5. Correspondence weighting: 1x1 conv 256->128 + ReLU, 128->64 + ReLU, 64->1: the logit of c_i.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class NetConfig:
    """Hyper-parameters of the network (stored in checkpoints)."""

    #: Neighbours per correspondence in the 6-D kNN graph (itself included). Even.
    k: int = 16
    #: Where the scale layers run and what the stride between scales 2 and 3 is:
    #: "neighbour": on every edge, scale 3 on the K/2 nearest (the first shipped models);
    #: "graph": on points after EdgeConv's max over the K neighbours, scale 3 on scale 2
    #: max-pooled over each point's K/2 nearest graph neighbours (a coarser scale; 3x fewer MACs);
    #: "point": on points, stride over the correspondence axis (order-dependent; for tests only).
    stride_axis: str = "neighbour"
    #: Output feature width.
    feature_dim: int = 256
    #: Edge embedding: "paper" (m_i, m_j - m_i), 12 channels; "length" adds a 13th, the
    #: rotation-invariant length difference | |x_j - x_i| - |y_j - y_i| | (in tau units);
    #: "pointnet" drops the graph (each correspondence alone: 6 channels, K = 1).
    edge: str = "paper"
    #: Two more edge channels (s_i, s_j - s_i) from the spatial-compatibility degree
    #: s_i = sum_j max(0, 1 - (|x_i - x_j| - |y_i - y_j|)^2 / tau^2), divided by its maximum:
    #: the global, rotation-invariant signal of the learning-free solver. An input `degree [B, N]`
    #: (computed in Rust at inference, by `compatibility_degree` in training).
    degree_input: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


def normalise_pair(corr: torch.Tensor, tau_m: torch.Tensor) -> torch.Tensor:
    """[B, N, 6] metres -> [B, N, 6]: each side centred on its own centroid, divided by tau."""
    x = corr[..., :3]
    y = corr[..., 3:]
    x = x - x.mean(dim=1, keepdim=True)
    y = y - y.mean(dim=1, keepdim=True)
    scale = tau_m.reshape(-1, 1, 1).to(corr.dtype)
    return torch.cat([x, y], dim=-1) / scale


def knn_graph(m: torch.Tensor, k: int) -> torch.Tensor:
    """Indices [B, N, k] of the k nearest points of each point of m [B, N, C], nearest first.

    Ranks row i by 2 m_i . m_j - |m_j|^2 = |m_i|^2 - |m_i - m_j|^2 (largest first): the same order
    as the distance, one N x N pass fewer than forming the distance itself."""
    sq = (m * m).sum(dim=-1)  # [B, N]
    score = 2.0 * torch.bmm(m, m.transpose(1, 2)) - sq.unsqueeze(1)
    return torch.topk(score, k, dim=-1, largest=True, sorted=True).indices


def compatibility_degree(corr: torch.Tensor, tau_m: torch.Tensor) -> torch.Tensor:
    """[B, N, 6] metres, tau [B] -> [B, N]: s_i = sum_{j != i} max(0, 1 - d_ij^2 / tau^2) with
    d_ij = | |x_i - x_j| - |y_i - y_j| | (dfc-core's `SoaCorrespondences::degrees`, sigma = tau)."""
    x, y = corr[..., :3], corr[..., 3:]
    d = torch.cdist(x, x) - torch.cdist(y, y)
    t2 = (tau_m.reshape(-1, 1, 1).to(corr.dtype)) ** 2
    c = (1.0 - d * d / t2).clamp_min(0.0)
    return c.sum(dim=-1) - 1.0


def edge_features(m: torch.Tensor, idx: torch.Tensor, length: bool = False,
                  extra: torch.Tensor | None = None) -> torch.Tensor:
    """(m_i, m_j - m_i) for every edge: [B, N, 6], [B, N, K] -> [B, 12, N, K]; with `length`, a
    channel | |dx| - |dy| | (dx, dy: the source and target halves of m_j - m_i); with `extra`
    [B, N, E], channels (e_i, e_j - e_i) after those."""
    b, n, c = m.shape
    k = idx.shape[-1]
    if extra is not None:
        m = torch.cat([m, extra], dim=-1)
    cc = m.shape[-1]
    flat = idx.reshape(b, n * k, 1).expand(b, n * k, cc)
    nb = torch.gather(m, 1, flat).reshape(b, n, k, cc)
    centre = m.unsqueeze(2).expand(b, n, k, cc)
    d = nb - centre
    parts = [centre[..., :c], d[..., :c]]
    if length:
        h = c // 2
        dx = (d[..., :h] * d[..., :h]).sum(dim=-1, keepdim=True).clamp_min(1e-12).sqrt()
        dy = (d[..., h:c] * d[..., h:c]).sum(dim=-1, keepdim=True).clamp_min(1e-12).sqrt()
        parts.append((dx - dy).abs())
    if extra is not None:
        parts += [centre[..., c:], d[..., c:]]
    e = torch.cat(parts, dim=-1)  # [B, N, K, channels]
    return e.permute(0, 3, 1, 2)


def graph_max_pool(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x [B, C, N], idx [B, N, K'] -> [B, C, N]: per point, the channel-wise max of x over its
    K' graph neighbours (itself included: idx[:, i, 0] == i)."""
    b, c, n = x.shape
    k = idx.shape[-1]
    rows = x.transpose(1, 2)  # [B, N, C]
    flat = idx.reshape(b, n * k, 1).expand(b, n * k, c)
    nb = torch.gather(rows, 1, flat).reshape(b, n, k, c)
    return nb.amax(dim=2).transpose(1, 2)


def _conv2d(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU())


def _conv1d(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(cin, cout, 1, bias=False), nn.BatchNorm1d(cout), nn.ReLU())


class DfcNet(nn.Module):
    """Features and confidence from raw correspondences; see the module docs."""

    def __init__(self, cfg: NetConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or NetConfig()
        if self.cfg.k % 2 or self.cfg.k < 2:
            raise ValueError(f"k must be even and >= 2, got {self.cfg.k}")
        if self.cfg.stride_axis not in ("neighbour", "graph", "point"):
            raise ValueError(f"stride_axis must be 'neighbour', 'graph' or 'point', got {self.cfg.stride_axis!r}")
        if self.cfg.edge not in ("paper", "length", "pointnet"):
            raise ValueError(f"edge must be 'paper', 'length' or 'pointnet', got {self.cfg.edge!r}")
        conv = _conv2d if self.cfg.stride_axis == "neighbour" else _conv1d
        cin = {"paper": 12, "length": 13, "pointnet": 6}[self.cfg.edge]
        if self.cfg.degree_input:
            cin += 1 if self.cfg.edge == "pointnet" else 2
        self.edge = _conv2d(cin, 64)
        self.scale1 = nn.Sequential(conv(64, 64), conv(64, 64))
        self.scale2 = nn.Sequential(conv(64, 64), conv(64, 64))
        self.scale3 = nn.Sequential(conv(64, 128), conv(128, 128))
        self.merge = _conv1d(256, self.cfg.feature_dim)
        self.head = nn.Sequential(
            nn.Conv1d(self.cfg.feature_dim, 128, 1), nn.ReLU(),
            nn.Conv1d(128, 64, 1), nn.ReLU(),
            nn.Conv1d(64, 1, 1),
        )

    def forward(self, corr: torch.Tensor, tau_m: torch.Tensor, knn_index: torch.Tensor | None = None,
                degree: torch.Tensor | None = None):
        """corr [B, N, 6] metres, tau_m [B] or [1] metres (degree [B, N] for `degree_input`
        models; computed here if not given) -> (features [B, N, 256] unit rows,
        confidence [B, N] in (0, 1), logits [B, N])."""
        m = normalise_pair(corr, tau_m)
        extra = None
        if self.cfg.degree_input:
            if degree is None:
                degree = compatibility_degree(corr, tau_m)
            extra = (degree / degree.amax(dim=1, keepdim=True).clamp_min(1e-6)).unsqueeze(-1)
        if self.cfg.edge == "pointnet":
            mm = m if extra is None else torch.cat([m, extra], dim=-1)
            e = self.edge(mm.transpose(1, 2).unsqueeze(3))  # [B, 64, N, 1]: no graph
            s1 = self.scale1(e)
            s2 = self.scale2(s1)
            s3 = self.scale3(s2)
            merged = torch.cat([s1, s2, s3], dim=1).squeeze(3)
            return self._heads(merged)
        idx = knn_graph(m, self.cfg.k) if knn_index is None else knn_index
        e = self.edge(edge_features(m, idx, self.cfg.edge == "length", extra))  # [B, 64, N, K]
        if self.cfg.stride_axis == "neighbour":
            s1 = self.scale1(e)
            s2 = self.scale2(s1)
            s3 = self.scale3(s2[:, :, :, : self.cfg.k // 2])  # stride 2: the K/2 nearest
            merged = torch.cat([s1.amax(dim=3), s2.amax(dim=3), s3.amax(dim=3)], dim=1)
        elif self.cfg.stride_axis == "graph":
            g = e.amax(dim=3)  # [B, 64, N]: EdgeConv, max over the K neighbours
            s1 = self.scale1(g)
            s2 = self.scale2(s1)
            s3 = self.scale3(graph_max_pool(s2, idx[:, :, : self.cfg.k // 2]))
            merged = torch.cat([s1, s2, s3], dim=1)
        else:
            g = e.amax(dim=3)  # [B, 64, N]
            s1 = self.scale1(g)
            s2 = self.scale2(s1)
            s3 = self.scale3(s2[:, :, ::2])  # stride 2 over the correspondence axis
            up = s3.repeat_interleave(2, dim=2)[:, :, : g.shape[2]]
            merged = torch.cat([s1, s2, up], dim=1)
        return self._heads(merged)

    def _heads(self, merged: torch.Tensor):
        f = self.merge(merged)  # [B, 256, N]
        logits = self.head(f).squeeze(1)  # [B, N]
        feats = f.transpose(1, 2)
        feats = feats / feats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        return feats, torch.sigmoid(logits), logits
