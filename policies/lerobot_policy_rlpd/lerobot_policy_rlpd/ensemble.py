"""A critic ensemble computed as one batched network (stacked weights), not a Python loop over members.

On a CPU the ensemble's cost is dominated by elementwise work over E x B x 256 activations, so every layer is a
single batched kernel: `baddbmm` for the dense layers (one wide `addmm` for the first, whose input all members
share) and one `layer_norm` plus one `addcmul` for the per-member LayerNorms. Passing `members` evaluates only those
members (RLPD's target needs just 2 of 10). `bf16_matmul` runs the hidden dense layers in bfloat16 (float32
accumulation and master weights; ~3-4x faster GEMMs on CPUs with AVX512-BF16/AMX), keeping LayerNorm, ReLU and the
Q head in float32.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class EnsembleLinear(nn.Module):
    """E independent dense layers: (E, B, in) or (B, in) -> (E, B, out)."""

    def __init__(self, num_members: int, in_features: int, out_features: int, gain: float = math.sqrt(2)):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_members, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, out_features))
        for w in self.weight.data:  # orthogonal per member, as RLPD's default_init
            nn.init.orthogonal_(w.T, gain=gain)

    def forward(self, x: Tensor, members: Tensor | None = None) -> Tensor:
        w, b = (self.weight, self.bias) if members is None else (self.weight[members], self.bias[members])
        if x.dim() == 2:  # the same input for every member: one wide GEMM beats E small ones
            e, i, o = w.shape
            y = torch.addmm(b.reshape(1, e * o), x, w.permute(1, 0, 2).reshape(i, e * o))
            return y.view(-1, e, o).transpose(0, 1)
        return torch.baddbmm(b, x, w)


class EnsembleLayerNorm(nn.Module):
    """A LayerNorm with its own scale and shift per member."""

    def __init__(self, num_members: int, dim: int, eps: float = 1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_members, 1, dim))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, dim))
        self.eps = eps

    def forward(self, x: Tensor, members: Tensor | None = None) -> Tensor:
        w, b = (self.weight, self.bias) if members is None else (self.weight[members], self.bias[members])
        return torch.addcmul(b, F.layer_norm(x, x.shape[-1:], eps=self.eps), w)


class CriticEnsemble(nn.Module):
    """E critics Q(z, a) -> (E, B): Dense -> LayerNorm -> ReLU per hidden layer, then Dense(1)."""

    def __init__(
        self,
        num_members: int,
        in_features: int,
        hidden_dims: list[int],
        layer_norm: bool = True,
        bf16_matmul: bool = False,
    ):
        super().__init__()
        self.num_members = num_members
        self.bf16_matmul = bf16_matmul
        dims = [in_features, *hidden_dims]
        self.linears = nn.ModuleList(EnsembleLinear(num_members, i, o) for i, o in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(EnsembleLayerNorm(num_members, o) for o in hidden_dims) if layer_norm else None
        self.head = EnsembleLinear(num_members, dims[-1], 1)

    def forward(self, x: Tensor, members: Tensor | None = None) -> Tensor:
        for i, linear in enumerate(self.linears):
            with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=self.bf16_matmul):
                x = linear(x, members)
            x = x.float()  # LayerNorm, ReLU and the Q head stay float32
            if self.norms is not None:
                x = self.norms[i](x, members)
            x = F.relu(x)
        return self.head(x, members).squeeze(-1)
