"""Network building blocks: the MLP and the bidirectional-LSTM dynamics encoder.

:func:`train_forward` is the training path's MLP call: the same function as ``mlp(x)`` (to float32
rounding), each Linear(+ReLU) one oneDNN kernel with its ReLU fused, and oneDNN's kernels for the
backward too (:class:`_OneDNNLinear`). On this project's AMD CPU torch's default matrix products
(MKL) run at half oneDNN's rate at a training batch's sizes (256 windows × 61 states × 128 units:
``docs/experiments/2026-12-25-train-speed.md``). Anywhere else (a GPU, float64, no oneDNN) it is
``mlp(x)``; inference keeps ``mlp(x)`` everywhere.
"""

from __future__ import annotations

import torch
from torch import nn

#: rows below which :func:`train_forward` keeps torch's own Linear (oneDNN pays off on large batches)
ONEDNN_MIN_ROWS = 1024


class MLP(nn.Sequential):
    """``hidden_layers`` Linear+ReLU layers of width ``hidden``, then a linear output layer.

    Input (..., in_dim) -> output (..., out_dim). The paper's encoder, decoder and
    phi_dynamics networks are ``MLP(in, out, hidden=128, hidden_layers=4)``.
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 128, hidden_layers: int = 4) -> None:
        layers: list[nn.Module] = []
        width = in_dim
        for _ in range(hidden_layers):
            layers += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        layers.append(nn.Linear(width, out_dim))
        super().__init__(*layers)
        self.in_dim = in_dim
        self.out_dim = out_dim

    def value_and_jacobian(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Output ``(M, out)`` and Jacobian ``∂out/∂x (M, out, in)`` at ``x (M, in)``.

        One forward pass keeps each ReLU's mask; the Jacobian is the reverse product
        ``W_L D_{L-1} W_{L-1} … D_1 W_1`` (``D`` the masks, ReLU'(0) = 0 as in autograd),
        ``out`` rows at a time: with few outputs (out ≪ hidden) this costs about ``out`` forward
        passes and needs no autograd."""
        linears = [m for m in self if isinstance(m, nn.Linear)]
        masks = []
        h = x
        for lin in linears[:-1]:
            h = lin(h)
            masks.append((h > 0).to(h.dtype))
            h = h.clamp_min(0.0)
        y = linears[-1](h)
        M, out = len(x), self.out_dim
        jac = linears[-1].weight.expand(M, -1, -1)  # (M, out, hidden)
        for lin, mask in zip(reversed(linears[:-1]), reversed(masks)):
            jac = ((jac * mask[:, None, :]).reshape(M * out, -1) @ lin.weight).reshape(M, out, -1)
        return y, jac


class StateInclusiveEncoder(MLP):
    """``z = [x, ψ(x)]``: the observation itself followed by an MLP's ``out_dim − in_dim``
    features (state-inclusive observables, as in EDMD and Deep Koopman). Input ``(..., in)`` ->
    ``(..., out)``; with :func:`coordinate_decoder` the round trip x → z → x is exact."""

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 128, hidden_layers: int = 4) -> None:
        if out_dim <= in_dim:
            raise ValueError(f"a state-inclusive latent needs more dimensions ({out_dim}) than the observation ({in_dim})")
        super().__init__(in_dim, out_dim - in_dim, hidden, hidden_layers)
        #: the size of z (``out_dim`` stays the MLP's own, ψ's, for the MLP's code)
        self.latent_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x, super().forward(x)], dim=-1)

    def value_and_jacobian(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        psi, jac = super().value_and_jacobian(x)
        eye = torch.eye(self.in_dim, dtype=x.dtype).expand(len(x), -1, -1)
        return torch.cat([x, psi], dim=-1), torch.cat([eye, jac], dim=1)


def coordinate_decoder(latent_dim: int, obs_dim: int) -> MLP:
    """The decoder of a state-inclusive latent: the first ``obs_dim`` coordinates of z, as a
    one-layer :class:`MLP` with weight ``[I 0]`` and bias 0, frozen (``requires_grad`` off)."""
    decoder = MLP(latent_dim, obs_dim, hidden_layers=0)
    with torch.no_grad():
        decoder[0].weight.zero_()
        decoder[0].weight[:, :obs_dim] = torch.eye(obs_dim)
        decoder[0].bias.zero_()
    decoder.requires_grad_(False)
    return decoder


class DynamicsEncoder(nn.Module):
    """Bidirectional LSTM over a context sequence -> Gaussian posterior over the embedding d.

    ``forward(seq (B, N, in_dim)) -> (mean (B, embed_dim), logvar (B, embed_dim))``.
    The last layer's final hidden states of the forward and backward directions
    (2 · hidden) are mapped linearly to the mean and the log-variance.
    """

    def __init__(self, in_dim: int, embed_dim: int, hidden: int = 32, layers: int = 2) -> None:
        super().__init__()
        self.lstm = nn.LSTM(in_dim, hidden, num_layers=layers, batch_first=True, bidirectional=True)
        self.to_stats = nn.Linear(2 * hidden, 2 * embed_dim)
        self.embed_dim = embed_dim

    def forward(self, seq: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        _, (h_n, _) = self.lstm(seq)  # h_n: (layers * 2, B, hidden)
        summary = torch.cat([h_n[-2], h_n[-1]], dim=-1)  # last layer: forward, backward
        mean, logvar = self.to_stats(summary).chunk(2, dim=-1)
        return mean, logvar


def _onednn_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, relu: bool) -> torch.Tensor:
    """``x (M, in) @ weightᵀ (in, out) + bias``, ReLU fused when ``relu``, as one oneDNN kernel."""
    return torch.ops.mkldnn._linear_pointwise(x, weight, bias, "relu" if relu else "none", [], "")


class _OneDNNLinear(torch.autograd.Function):
    """``relu?(x Wᵀ + b)`` for ``x (M, in)`` contiguous float32 on the CPU, forward and backward in
    oneDNN: the input gradient ``g W`` by the same kernel, ``gᵀ x`` and ``Σ g`` by
    ``mkldnn_linear_backward_weights``. ReLU'(0) = 0, as autograd's."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,  # noqa: ANN001
                relu: bool) -> torch.Tensor:
        y = _onednn_linear(x, weight, bias, relu)
        ctx.relu = relu
        ctx.save_for_backward(x, weight, y if relu else None)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # noqa: ANN001, ANN205
        x, weight, y = ctx.saved_tensors
        grad = grad.contiguous()
        if ctx.relu:
            grad = torch.ops.aten.threshold_backward(grad, y, 0.0)
        grad_x = grad_w = grad_b = None
        if ctx.needs_input_grad[0]:
            grad_x = _onednn_linear(grad, weight.t().contiguous(), None, False)
        if ctx.needs_input_grad[1] or ctx.needs_input_grad[2]:
            grad_w, grad_b = torch.ops.aten.mkldnn_linear_backward_weights(
                grad.to_mkldnn(), x.to_mkldnn(), weight.detach().to_mkldnn(), True)
        return grad_x, grad_w, grad_b, None


def onednn_usable(x: torch.Tensor) -> bool:
    """Whether :func:`train_forward` runs ``x`` through oneDNN: a float32 CPU tensor of at least
    :data:`ONEDNN_MIN_ROWS` rows, with torch's oneDNN kernels available."""
    return (x.device.type == "cpu" and x.dtype == torch.float32 and x.numel() >= ONEDNN_MIN_ROWS * x.shape[-1]
            and torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_linear_pointwise"))


def train_forward(module: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """``module(x)`` for ``x (..., in)``, through oneDNN for an :class:`MLP` (a
    :class:`StateInclusiveEncoder` too) when :func:`onednn_usable`; any other module or input as
    ``module(x)``. Same outputs and gradients up to float32 rounding."""
    if not isinstance(module, MLP) or not onednn_usable(x):
        return module(x)
    lead = x.shape[:-1]
    h = x.reshape(-1, x.shape[-1]).contiguous()
    layers = list(module)
    linears = layers[0::2]
    if (not all(isinstance(m, nn.Linear) and m.bias is not None for m in linears)
            or not all(type(m) is nn.ReLU for m in layers[1::2])):
        return module(x)  # not the Linear/ReLU alternation this path knows
    for i, lin in enumerate(linears):
        h = _OneDNNLinear.apply(h, lin.weight, lin.bias, i < len(linears) - 1)
    h = h.reshape(*lead, h.shape[-1])
    if isinstance(module, StateInclusiveEncoder):
        return torch.cat([x, h], dim=-1)
    return h
