"""The exported inference graph of a `stride_axis="graph"` network: the same function as
`DfcNet.forward` in eval mode, rewritten for ONNX Runtime's CPU kernels.

Training keeps `DfcNet` (Conv + BatchNorm on [B, C, N, K] tensors, the layout PyTorch trains
fast). Exported as is, that layout costs ONNX Runtime about as much in data movement as in
arithmetic (N = 5000, one thread: 15 of 30 ms in `Expand`, `GatherElements`, `Transpose`, the
NCHWc reorders and the reductions around them). This module computes the same outputs from the
same weights with:

- BatchNorm folded into every 1x1 convolution, each one a `Gemm` on rows [N, C] (one pair per
  graph, batch 1: the batch axis is dropped on entry and added back on exit);
- neighbour rows fetched with `Gather` on a flat index (no expanded [N k, C] index tensors);
- the EdgeConv split by linearity. Its pre-activation on edge (i, j) is
  `W [m_i, m_j - m_i, l_ij, s_i, s_j - s_i] + b = A_i + B_j + w_l l_ij`, with
  `A = [m, s] (W_c - W_d | w_cs - w_ds)^T + b` and `B = [m, s] (W_d | w_ds)^T` per point, and
  since ReLU is monotone, `max_j relu(A_i + B_j + w_l l_ij) = relu(A_i + max_j (B_j + w_l l_ij))`:
  one [N, 7] x [7, 128] product per point instead of a 15-channel product on every edge, and no
  [N, K, 15] edge tensor.

`tests/test_inference.py` checks it against `DfcNet` to float rounding; the Rust parity test
checks the exported file against the golden outputs of `DfcNet`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .network import DfcNet


def _fold(conv: nn.Module, bn: nn.Module | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """A 1x1 convolution (and the BatchNorm after it) as (W [C_out, C_in], b [C_out]), in f64."""
    w = conv.weight.detach().double().reshape(conv.out_channels, -1)
    b = conv.bias.detach().double() if conv.bias is not None else torch.zeros(conv.out_channels, dtype=torch.float64)
    if bn is not None:
        s = bn.weight.detach().double() / torch.sqrt(bn.running_var.detach().double() + bn.eps)
        w = w * s[:, None]
        b = (b - bn.running_mean.detach().double()) * s + bn.bias.detach().double()
    return w, b


class _Linear(nn.Module):
    """`relu?(x W^T + b)` on rows [N, C_in] (a `Gemm` in ONNX)."""

    def __init__(self, w: torch.Tensor, b: torch.Tensor, relu: bool) -> None:
        super().__init__()
        self.register_buffer("w", w.float().contiguous())
        self.register_buffer("b", b.float().contiguous())
        self.relu = relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.linear(x, self.w, self.b)
        return torch.relu(y) if self.relu else y


def _block(seq: nn.Sequential) -> nn.Sequential:
    """A `_conv1d` stack (Conv, BN, ReLU per item) as folded `_Linear`s."""
    return nn.Sequential(*[_Linear(*_fold(item[0], item[1]), relu=True) for item in seq])


class InferenceNet(nn.Module):
    """(correspondences [1, N, 6], tau_m [1], knn_index [1, N, K], degree [1, N] if the network
    takes it) -> (features [1, N, 256], confidence [1, N]): `DfcNet`'s eval forward, batch 1."""

    def __init__(self, net: DfcNet) -> None:
        super().__init__()
        cfg = net.cfg
        if cfg.stride_axis != "graph" or cfg.edge == "pointnet":
            raise ValueError(f"InferenceNet rewrites stride_axis='graph' graph networks, got {cfg}")
        self.k = cfg.k
        self.length = cfg.edge == "length"
        self.degree = cfg.degree_input
        w, b = _fold(net.edge[0], net.edge[1])  # [64, cin]: centre(6), diff(6), [length], [s_i, s_j - s_i]
        wc, wd = w[:, 0:6], w[:, 6:12]
        at = 12
        wl = None
        if self.length:
            wl = w[:, at]
            at += 1
        wa, wb = [wc - wd], [wd]
        if self.degree:
            wa.append((w[:, at] - w[:, at + 1])[:, None])
            wb.append(w[:, at + 1][:, None])
        self.width = w.shape[0]
        # per point: A = p (W_c - W_d | w_cs - w_ds)^T + b; per edge: [p_j, l_ij] (W_d | w_ds | w_l)^T
        self.a = _Linear(torch.cat(wa, 1), b, relu=False)
        wq = wb + ([wl[:, None]] if wl is not None else [])
        self.q = _Linear(torch.cat(wq, 1), torch.zeros_like(b), relu=False)
        self.scale1 = _block(net.scale1)
        self.scale2 = _block(net.scale2)
        self.scale3 = _block(net.scale3)
        self.merge = _Linear(*_fold(net.merge[0], net.merge[1]), relu=True)
        h = net.head
        self.head = nn.Sequential(
            _Linear(*_fold(h[0]), relu=True), _Linear(*_fold(h[2]), relu=True), _Linear(*_fold(h[4]), relu=False)
        )

    def forward(self, correspondences: torch.Tensor, tau_m: torch.Tensor, knn_index: torch.Tensor,
                degree: torch.Tensor | None = None):
        c = correspondences[0]  # [N, 6]
        n = c.shape[0]
        x = c[:, :3] - c[:, :3].mean(dim=0, keepdim=True)
        y = c[:, 3:] - c[:, 3:].mean(dim=0, keepdim=True)
        m = torch.cat([x, y], dim=1) / tau_m.reshape(1, 1)  # [N, 6]
        p = m
        if self.degree:
            d = degree[0]
            s = d / d.amax(dim=0, keepdim=True).clamp_min(1e-6)
            p = torch.cat([m, s[:, None]], dim=1)
        idx = knn_index[0].reshape(-1)  # [N K]
        pj = p.index_select(0, idx)  # [N K, 6 or 7]
        q = pj
        if self.length:
            dm = pj[:, :6].reshape(n, self.k, 6) - m[:, None, :]
            dx = (dm[..., :3] * dm[..., :3]).sum(dim=-1).clamp_min(1e-12).sqrt()
            dy = (dm[..., 3:] * dm[..., 3:]).sum(dim=-1).clamp_min(1e-12).sqrt()
            q = torch.cat([pj, (dx - dy).abs().reshape(-1, 1)], dim=1)
        e = self.q(q).reshape(n, self.k, self.width)
        g = torch.relu(self.a(p) + e.amax(dim=1))  # [N, 64]: EdgeConv
        s1 = self.scale1(g)
        s2 = self.scale2(s1)
        half = knn_index[0, :, : self.k // 2].reshape(-1)
        pooled = s2.index_select(0, half).reshape(n, self.k // 2, s2.shape[1]).amax(dim=1)
        s3 = self.scale3(pooled)
        f = self.merge(torch.cat([s1, s2, s3], dim=1))  # [N, 256]
        logits = self.head(f)[:, 0]
        feats = f / f.norm(dim=1, keepdim=True).clamp_min(1e-12)
        return feats[None], torch.sigmoid(logits)[None]
