"""A critic ensemble computed as one batched network (stacked weights), not a Python loop over members.

Every layer is one batched kernel over (E, B, features) activations kept contiguous: `baddbmm` for the hidden
layers (the first one broadcasts the input all members share, so no transpose copy follows), one `layer_norm`
plus one `addcmul` for the per-member LayerNorms, and a multiply-sum for the Q head (a batched GEMM with one
output column is several times slower on a CPU, in the forward and above all in its outer-product backward).
Passing `members` evaluates only those members (RLPD's target needs just 2 of 10).

`bf16_matmul` feeds the hidden GEMMs bfloat16 operands (float32 master weights, accumulation, LayerNorm, ReLU
and Q head): the precision JAX uses by default for float32 matmuls on TPUs, where RLPD was developed; on CPUs
with AVX512-BF16 or AMX those GEMMs run ~2.5x faster (scripts/bench_rlpd.py).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class EnsembleLinear(nn.Module):
    """E independent dense layers: (E, B, in) or (B, in) -> (E, B, out)."""

    def __init__(self, num_members: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_members, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, out_features))
        # Xavier-uniform per member (fan_in, fan_out of one member): RLPD's default_init
        for w in self.weight.data:
            nn.init.xavier_uniform_(w.T)

    def params(self, members: Tensor | None) -> tuple[Tensor, Tensor]:
        """(weight, bias) of all members or of `members` only."""
        return (self.weight, self.bias) if members is None else (self.weight[members], self.bias[members])

    def forward(self, x: Tensor, members: Tensor | None = None, bf16: bool = False) -> Tensor:
        w, b = self.params(members)
        if x.dim() == 2:  # the input every member shares: a broadcast view, not E copies
            x = x.expand(w.shape[0], *x.shape)
        if w.shape[-1] == 1:  # Q head: multiply-sum beats a one-column batched GEMM
            return (x * w.transpose(1, 2)).sum(-1, keepdim=True) + b
        if bf16:
            return torch.bmm(x.to(torch.bfloat16), w.to(torch.bfloat16)).float() + b
        return torch.baddbmm(b, x, w)


class EnsembleLayerNorm(nn.Module):
    """A LayerNorm with its own scale and shift per member."""

    def __init__(self, num_members: int, dim: int, eps: float = 1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_members, 1, dim))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, dim))
        self.eps = eps

    def params(self, members: Tensor | None) -> tuple[Tensor, Tensor]:
        """(scale, shift) of all members or of `members` only."""
        return (self.weight, self.bias) if members is None else (self.weight[members], self.bias[members])

    def forward(self, x: Tensor, members: Tensor | None = None) -> Tensor:
        w, b = self.params(members)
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
        self.norms = (
            nn.ModuleList(EnsembleLayerNorm(num_members, o) for o in hidden_dims) if layer_norm else None
        )
        self.head = EnsembleLinear(num_members, dims[-1], 1)

    def forward(self, x: Tensor, members: Tensor | None = None) -> Tensor:
        for i, linear in enumerate(self.linears):
            x = linear(x, members, self.bf16_matmul)
            if self.norms is not None:
                x = self.norms[i](x, members)
            x = F.relu(x)
        return self.head(x, members).squeeze(-1)
