"""`ln_relu`: the critic ensemble's bias + per-member LayerNorm + affine + ReLU as one CPU kernel (`csrc/ln_relu.cpp`).

It is a `torch.library` custom op with its own backward, so `torch.compile` keeps it whole as an extern kernel
(inductor's generated code for this block is the update's largest cost on a CPU: docs/rlpd.md). The C++ source is
built once per machine with the host's instruction set (`torch.utils.cpp_extension`, about 30 s, cached under
`TORCH_EXTENSIONS_DIR` or `~/.cache/torch_extensions` in a folder named after the CPU's features, so that a home
folder shared by different machines never loads a build for another CPU). `available()` says whether the build
works here; the ensemble falls back to the composite ops (same float32 math) where it does not (with a warning), and
off the CPU or for other dtypes (silently: the kernel is a CPU float32/bfloat16 kernel).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import shutil
import time
from pathlib import Path
from types import ModuleType

import torch
import torch.nn.functional as F
from torch import Tensor

logger = logging.getLogger(__name__)

SOURCE = Path(__file__).parent / "csrc" / "ln_relu.cpp"
CFLAGS = ["-O3", "-march=native", "-mprefer-vector-width=512", "-fopenmp", "-std=c++17"]


def _cpu_tag() -> str:
    """A short hash of the CPU's model and feature flags (a -march=native build runs only where they match)."""
    text = platform.machine()
    try:
        info = Path("/proc/cpuinfo").read_text()
        lines = [ln for ln in info.splitlines() if ln.startswith(("model name", "flags"))]
        text += "".join(sorted(set(lines)))
    except OSError:
        text += platform.processor()
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _ninja_on_path() -> None:
    """`torch.utils.cpp_extension` runs `ninja` from PATH: where no system ninja is there, the `ninja` wheel's is
    (a virtual environment used without activating it has its bin folder off PATH)."""
    if shutil.which("ninja") is not None:
        return
    try:
        import ninja
    except ImportError:
        return
    os.environ["PATH"] = ninja.BIN_DIR + os.pathsep + os.environ.get("PATH", "")


# A build takes under a minute; a build lock older than this was left by a build that was killed, and torch would
# wait on it forever (its FileBaton polls until the file goes).
STALE_BUILD_LOCK_S = 600.0


def _clear_stale_build_lock(name: str) -> None:
    from torch.utils.cpp_extension import _get_build_directory

    lock = Path(_get_build_directory(name, verbose=False)) / "lock"
    try:
        age = time.time() - lock.stat().st_mtime
    except OSError:
        return
    if age > STALE_BUILD_LOCK_S:
        logger.warning("removing %s, left %.0f s ago by a build that did not finish (a build takes under a "
                       "minute); building again", lock, age)
        lock.unlink(missing_ok=True)


@functools.cache
def _extension() -> ModuleType | None:
    from torch.utils.cpp_extension import load

    _ninja_on_path()
    name = f"rlpd_ln_relu_{_cpu_tag()}"
    try:
        _clear_stale_build_lock(name)
        return load(name=name, sources=[str(SOURCE)], extra_cflags=CFLAGS, verbose=False)
    except Exception as err:  # noqa: BLE001 (no compiler, no ninja, an unsupported -march: fall back, say why)
        logger.warning("the fused LayerNorm + ReLU kernel could not be built (%s); the critic ensemble uses the "
                       "composite ops instead (same float32 math, slower)", err)
        return None


def available() -> bool:
    """Whether the kernel builds and loads on this machine (builds it on the first call)."""
    return _extension() is not None


def _ext() -> ModuleType:
    ext = _extension()
    if ext is None:
        raise RuntimeError("the fused LayerNorm + ReLU kernel is not built on this machine (see the warning above); "
                           "check fused_ln_relu.available() before calling it, or set fused_layernorm=false")
    return ext


@torch.library.custom_op("rlpd::ln_relu_fwd", mutates_args=(), device_types="cpu")
def _fwd(x: Tensor, lin_bias: Tensor, weight: Tensor, bias: Tensor, eps: float, out_bf16: bool
         ) -> tuple[Tensor, Tensor, Tensor]:
    y, mean, rstd = _ext().fwd(x.contiguous(), lin_bias, weight, bias, eps, out_bf16)
    return y, mean, rstd


@_fwd.register_fake
def _(x, lin_bias, weight, bias, eps, out_bf16):
    e, b, _ = x.shape
    y = x.new_empty(x.shape, dtype=torch.bfloat16 if out_bf16 else torch.float32)
    return y, x.new_empty((e, b), dtype=torch.float32), x.new_empty((e, b), dtype=torch.float32)


@torch.library.custom_op("rlpd::ln_relu_bwd", mutates_args=(), device_types="cpu")
def _bwd(grad: Tensor, x: Tensor, lin_bias: Tensor, weight: Tensor, bias: Tensor, mean: Tensor, rstd: Tensor,
         need_params: bool) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    dx, dlin, dw, db = _ext().bwd(grad.contiguous(), x.contiguous(), lin_bias, weight, bias, mean, rstd,
                                        need_params)
    return dx, dlin, dw, db


@_bwd.register_fake
def _(grad, x, lin_bias, weight, bias, mean, rstd, need_params):
    e, _, h = x.shape
    return (x.new_empty(x.shape), *(x.new_empty((e, 1, h), dtype=torch.float32) for _ in range(3)))


def _setup_context(ctx, inputs: tuple, output: tuple) -> None:
    """Keep what the backward recomputes the normalised rows from (input, parameters, mean, 1/std)."""
    x, lin_bias, weight, bias, _, _ = inputs
    _, mean, rstd = output
    ctx.save_for_backward(x, lin_bias, weight, bias, mean, rstd)
    ctx.mark_non_differentiable(mean, rstd)


def _backward(ctx, grad_y: Tensor, _grad_mean: Tensor, _grad_rstd: Tensor) -> tuple[Tensor | None, ...]:
    x, lin_bias, weight, bias, mean, rstd = ctx.saved_tensors
    need = ctx.needs_input_grad
    dx, dlin, dw, db = _bwd(grad_y, x, lin_bias, weight, bias, mean, rstd, bool(need[2] or need[3]))
    return (dx if need[0] else None, dlin if need[1] else None, dw if need[2] else None, db if need[3] else None,
            None, None)


torch.library.register_autograd("rlpd::ln_relu_fwd", _backward, setup_context=_setup_context)


@torch.library.custom_op("rlpd::ln_relu_head_fwd", mutates_args=(), device_types="cpu")
def _head_fwd(x: Tensor, lin_bias: Tensor, weight: Tensor, bias: Tensor, head_weight: Tensor, head_bias: Tensor,
              eps: float) -> tuple[Tensor, Tensor, Tensor]:
    q, mean, rstd = _ext().head_fwd(x.contiguous(), lin_bias, weight, bias, head_weight, head_bias, eps)
    return q, mean, rstd


@_head_fwd.register_fake
def _(x, lin_bias, weight, bias, head_weight, head_bias, eps):
    e, b, _ = x.shape
    return tuple(x.new_empty((e, b), dtype=torch.float32) for _ in range(3))


@torch.library.custom_op("rlpd::ln_relu_head_bwd", mutates_args=(), device_types="cpu")
def _head_bwd(grad: Tensor, x: Tensor, lin_bias: Tensor, weight: Tensor, bias: Tensor, head_weight: Tensor,
              mean: Tensor, rstd: Tensor, need_params: bool) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
    return tuple(_ext().head_bwd(grad, x.contiguous(), lin_bias, weight, bias, head_weight, mean, rstd,
                                       need_params))


@_head_bwd.register_fake
def _(grad, x, lin_bias, weight, bias, head_weight, mean, rstd, need_params):
    e, _, h = x.shape
    f32 = torch.float32
    return (x.new_empty(x.shape), *(x.new_empty((e, 1, h), dtype=f32) for _ in range(3)),
            x.new_empty((e, h, 1), dtype=f32), x.new_empty((e, 1, 1), dtype=f32))


def _head_setup_context(ctx, inputs: tuple, output: tuple) -> None:
    x, lin_bias, weight, bias, head_weight, _, _ = inputs
    _, mean, rstd = output
    ctx.save_for_backward(x, lin_bias, weight, bias, head_weight, mean, rstd)
    ctx.mark_non_differentiable(mean, rstd)


def _head_backward(ctx, grad_q: Tensor, _grad_mean: Tensor, _grad_rstd: Tensor) -> tuple[Tensor | None, ...]:
    x, lin_bias, weight, bias, head_weight, mean, rstd = ctx.saved_tensors
    need = ctx.needs_input_grad
    grads = _head_bwd(grad_q, x, lin_bias, weight, bias, head_weight, mean, rstd, bool(any(need[2:6])))
    return (*(g if n else None for g, n in zip(grads, need[:6], strict=True)), None)


torch.library.register_autograd("rlpd::ln_relu_head_fwd", _head_backward, setup_context=_head_setup_context)


def ln_relu(x: Tensor, lin_bias: Tensor, weight: Tensor, bias: Tensor, eps: float, out_bf16: bool = False) -> Tensor:
    """relu(LayerNorm(x + lin_bias) * weight + bias) over the last dim of (E, B, H) `x` (float32 or bfloat16),
    with (E, 1, H) float32 `lin_bias`, `weight`, `bias`; the result in bfloat16 when `out_bf16` (the next GEMM's
    operand), else float32."""
    return _fwd(x, lin_bias, weight, bias, eps, out_bf16)[0]


def ln_relu_head(x: Tensor, lin_bias: Tensor, weight: Tensor, bias: Tensor, head_weight: Tensor, head_bias: Tensor,
                 eps: float) -> Tensor:
    """The last hidden layer and the Q head in one pass: `ln_relu(...) @ head` per member, (E, B) float32, with
    (E, H, 1) `head_weight` and (E, 1, 1) `head_bias` (the hidden activations never leave the cache)."""
    return _head_fwd(x, lin_bias, weight, bias, head_weight, head_bias, eps)[0]


def ln_relu_reference(x: Tensor, lin_bias: Tensor, weight: Tensor, bias: Tensor, eps: float,
                      out_bf16: bool = False) -> Tensor:
    """The same function from composite ops (the path the ensemble takes without the kernel)."""
    y = F.relu(torch.addcmul(bias, F.layer_norm(x.float() + lin_bias, x.shape[-1:], eps=eps), weight))
    return y.to(torch.bfloat16) if out_bf16 else y
