"""The teacher-forced rollout loss of the latent linear models (VCNODETI and the oracle).

Per window a random start ``s ~ U{0..N}``; the discrete latent system runs from ``z_0 = enc(x_0)``
through step T-1, each next input being the encoded true state before the start (carried, masked
out of the loss) or, after it, with probability ``teacher_forcing``. One decoder pass over T
latents per window scores the prediction where the rollout runs (``recon``) and the encoded
true state elsewhere (``autoencoder``). :func:`rollout_masks` is also used by the CNODE baseline.
:func:`rollout_terms` is that scoring for masks drawn beforehand (VCNODETI draws them before it
encodes, to skip the backward of the encodings no gradient reaches); it runs the recurrence as
one autograd node (:func:`forced_recurrence_fused`; :func:`forced_recurrence` is the plain
step-by-step autograd version, its reference) and the decoder through
:func:`~vcnode.models.layers.train_forward`.
"""

from __future__ import annotations

import torch

from vcnode.models.latent import DiscreteSystem
from vcnode.models.layers import train_forward
from vcnode.models.solvers import matvec


def rollout_masks(
    batch: int, context_len: int, total: int, teacher_forcing: float, generator: torch.Generator | None,
    device: torch.device,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The random start and teacher-forcing masks used by VCNODETI's loss, for ``total`` steps.

    Per window a start ``s ~ U{0..context_len}``; returns ``predicted (B, total-1)`` (step t+1 lies
    inside the rollout, t+1 > s) and ``use_true (B, total-1)`` (the next step starts from the
    true state: before the start, or teacher-forced with probability ``teacher_forcing``).
    Draws, in this order, ``randint`` then ``rand`` from ``generator``.
    """
    start = torch.randint(0, context_len + 1, (batch,), generator=generator, device=device)
    steps = torch.arange(1, total, device=device)  # predicted time indices 1..total-1
    predicted = steps.unsqueeze(0) > start.unsqueeze(1)
    forced = torch.rand((batch, total - 1), generator=generator, device=device) < teacher_forcing
    return predicted, (~predicted) | forced


def forced_recurrence(
    disc: DiscreteSystem, z_true: torch.Tensor, u: torch.Tensor, use_true: torch.Tensor
) -> torch.Tensor:
    """``z_{t+1} = A_d z_t + B_d u_t + o_d`` from ``z_true[:, 0]``; after each step the next input is
    ``z_true[:, t+1]`` where ``use_true[:, t]``. ``z_true (B, T, nz)``, ``u (B, T-1, du)`` -> (B, T-1, nz)."""
    drive = torch.einsum("bij,bkj->bki", disc.B_d, u) + disc.o_d.unsqueeze(1)
    z, preds = z_true[:, 0], []
    for t in range(u.shape[1]):
        z_next = matvec(disc.A_d, z) + drive[:, t]
        preds.append(z_next)
        z = torch.where(use_true[:, t : t + 1], z_true[:, t + 1], z_next)
    return torch.stack(preds, dim=1)


class _ForcedRecurrence(torch.autograd.Function):
    """:func:`forced_recurrence` with its backward written out (the adjoint recurrence), so that a
    60-step rollout records one autograd node instead of a few hundred. Inputs ``A (B, n, n)``,
    ``drive (B, T-1, n)`` (``B_d u_t + o_d``), ``z_true (B, T, n)``, ``use_true (B, T-1)`` bool;
    output ``z_pred (B, T-1, n)``. Backward, with ``λ`` the gradient reaching the next state:
    ``g_t = ∂z_pred_t + (1 − m_t) λ``, ``∂z_true_{t+1} = m_t λ``, ``λ ← Aᵀ g_t``, ``∂z_true_0 = λ``,
    ``∂A = Σ_t g_t z_tᵀ``, ``∂drive_t = g_t``."""

    @staticmethod
    def forward(ctx, A: torch.Tensor, drive: torch.Tensor, z_true: torch.Tensor,  # noqa: ANN001, ANN205
                use_true: torch.Tensor):
        steps = drive.shape[1]
        preds = torch.empty_like(drive)
        inputs = torch.empty_like(drive)  # z_t, the state each step starts from
        keep = use_true.unsqueeze(-1)
        z = z_true[:, 0]
        for t in range(steps):
            inputs[:, t] = z
            z_next = matvec(A, z) + drive[:, t]
            preds[:, t] = z_next
            z = torch.where(keep[:, t], z_true[:, t + 1], z_next)
        ctx.save_for_backward(A, inputs, use_true)
        ctx.z_shape = z_true.shape
        return preds

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # noqa: ANN001, ANN205
        A, inputs, use_true = ctx.saved_tensors
        steps = inputs.shape[1]
        keep = use_true.unsqueeze(-1)
        grad_steps = torch.empty_like(inputs)
        grad_z = grad.new_zeros(ctx.z_shape) if ctx.needs_input_grad[2] else None
        A_t = A.transpose(1, 2)
        lam = torch.zeros_like(inputs[:, 0])
        for t in range(steps - 1, -1, -1):
            if grad_z is not None:
                grad_z[:, t + 1] = torch.where(keep[:, t], lam, 0.0)
            g = grad[:, t] + torch.where(keep[:, t], 0.0, lam)
            grad_steps[:, t] = g
            lam = matvec(A_t, g)
        if grad_z is not None:
            grad_z[:, 0] = lam
        grad_A = torch.bmm(grad_steps.transpose(1, 2), inputs) if ctx.needs_input_grad[0] else None
        return grad_A, grad_steps if ctx.needs_input_grad[1] else None, grad_z, None


def forced_recurrence_fused(
    disc: DiscreteSystem, z_true: torch.Tensor, u: torch.Tensor, use_true: torch.Tensor
) -> torch.Tensor:
    """:func:`forced_recurrence` (same arguments, same result) as one autograd node
    (:class:`_ForcedRecurrence`); the loss's recurrence."""
    drive = torch.einsum("bij,bkj->bki", disc.B_d, u) + disc.o_d.unsqueeze(1)
    return _ForcedRecurrence.apply(disc.A_d, drive, z_true, use_true)


def latent_rollout_loss(
    disc: DiscreteSystem,
    z_true: torch.Tensor,
    x: torch.Tensor,
    u: torch.Tensor,
    decoder: torch.nn.Module,
    context_len: int,
    teacher_forcing: float,
    generator: torch.Generator | None,
) -> dict[str, torch.Tensor]:
    """The rollout terms of the loss on windows of T = ``x.shape[1]`` steps.

    Args:
        disc: the windows' discrete latent systems (``A_d (B,nz,nz)``, ``B_d (B,nz,du)``, ``o_d (B,nz)``).
        z_true: (B, T, nz) encoded (possibly noisy) states.
        x: (B, T, dx) clean states (the targets); ``u (B, T, du)``, the last one unused.
        decoder: latents ``(..., nz)`` -> states ``(..., dx)``.
        context_len: N, the latest rollout start; ``teacher_forcing`` in [0, 1].
        generator: draws the masks (:func:`rollout_masks`, after any draws of the caller).

    Returns:
        Scalars ``recon`` (MSE of the decoded predictions on the rolled-out steps t > s),
        ``autoencoder`` (MSE of dec(enc(x_t)) for t <= s) and ``latent`` (MSE of the predicted
        latents against the detached encodings on the rolled-out steps).
    """
    batch, total, _ = x.shape
    predicted, use_true = rollout_masks(batch, context_len, total, teacher_forcing, generator, x.device)
    return rollout_terms(disc, z_true, x, u, decoder, predicted, use_true)


def rollout_terms(
    disc: DiscreteSystem,
    z_true: torch.Tensor,
    x: torch.Tensor,
    u: torch.Tensor,
    decoder: torch.nn.Module,
    predicted: torch.Tensor,
    use_true: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """:func:`latent_rollout_loss`'s terms for the masks ``predicted, use_true (B, T-1)`` of
    :func:`rollout_masks`; the decoder runs through :func:`~vcnode.models.layers.train_forward`."""
    batch, total, obs_dim = x.shape
    z_pred = forced_recurrence_fused(disc, z_true, u[:, : total - 1], use_true)  # (B, T-1, nz)

    mask = predicted.unsqueeze(-1)
    z_dec = torch.cat([z_true[:, :1], torch.where(mask, z_pred, z_true[:, 1:])], dim=1)
    sq_err = (train_forward(decoder, z_dec) - x) ** 2  # (B, T, dx)
    w_pred = torch.cat([predicted.new_zeros(batch, 1), predicted], dim=1).to(x.dtype).unsqueeze(-1)
    recon = (sq_err * w_pred).sum() / (w_pred.sum() * obs_dim)
    autoencoder = (sq_err * (1.0 - w_pred)).sum() / ((1.0 - w_pred).sum() * obs_dim)
    weight = predicted.to(x.dtype).unsqueeze(-1)
    latent = ((z_pred - z_true[:, 1:].detach()) ** 2 * weight).sum() / (weight.sum() * z_true.shape[-1])
    return dict(recon=recon, autoencoder=autoencoder, latent=latent)
