"""Lifting the pendulum task cost into the model's latent space, and the terminal cost.

Task cost (Pendulum-v1): ``θ² + 0.1 θ̇² + 0.001 u²`` with θ wrapped, θ = 0 upright.

**Observation-space quadratic.** The model sees ``x = (cos θ, sin θ, θ̇)``. With the target
``x* = (1, 0, 0)`` (upright, at rest) and ``W = diag(w_c, 1, 0.1)``

    (x - x*)ᵀ W (x - x*) = w_c (1 - cos θ)² + sin² θ + 0.1 θ̇²

equals ``θ² + 0.1 θ̇²`` to second order at upright (``sin² θ = θ² + O(θ⁴)``, ``(1 - cos θ)² =
O(θ⁴)``) and, with ``w_c = π²/4``, exactly at hanging down (``sin π = 0``, ``1 - cos π = 2``,
cost ``π²``); in between it stays within a factor 1.45 of θ² and is monotone in |θ|.

**Fixed lifting** (:func:`lift_cost`, ``method="jacobian"``). The lifted target is ``z_ref = encode(x*)``.
With ``J = ∂decode/∂z`` at ``z_ref`` (raw units), ``decode(z) ≈ decode(z_ref) + J (z - z_ref)``,
so ``Q = Jᵀ W J``: the latent cost is the observation cost of the linearised decoder.
``J`` has rank ≤ dx = 3, so ``Q`` is positive semi-definite; ``ridge · tr(Q)/nz · I`` is added
so that it is definite (keeps the latent plan from wandering in directions the decoder
ignores and makes the Riccati terminal cost well posed).

``method="fit"``: ``Q`` is the least-squares fit of ``(z - z_ref)ᵀ Q (z - z_ref)`` to the true
``θ² + 0.1 θ̇²`` over encoded states on a grid (θ ∈ [-π, π), θ̇ ∈ [-8, 8]), projected onto the
positive semi-definite cone (eigenvalues clipped at 0), plus the same ridge. It follows the
cost globally as well as a quadratic in z can; the Jacobian lift is exact only near upright.

``R = 0.001`` on the raw torque (the model's B acts on raw torque). A quadratic in z cannot
wrap angles, so neither lift is exact far from upright: this is a limit of the latent space.

**Re-linearised lifting** (:func:`gauss_newton_factors`, the controller's default).
A fixed quadratic in z follows θ² only near upright: the encoder is nonlinear, and with a
trained model the Jacobian lift was measured non-monotone in |θ| (cheaper hanging down
than at θ = 2), which leaves MPC no reason to swing up. Instead, every step, along the
latent trajectory the model predicts for the warm plan, the residual
``r = (wrap(θ - θ*), √0.1 (θ̇ - θ̇*))`` of the *decoded* state is linearised
(Gauss–Newton: ``Q_k = J_kᵀ J_k`` plus a small ridge, kept as the factors ``J_k``; targets
``z_t,k``), so the latent cost equals the task
cost at the linearisation points and the QP stays convex. ``(θ*, θ̇*)`` is the decoded
target :func:`decoded_target`, so ``z* = encode(upright)`` costs exactly zero.

**Terminal cost** (documented extension; only the identified model is used): ``Qf`` is the
cost-to-go of the identified linear latent system under LQR over ``2^doublings`` further
steps past the horizon, from ``2^doublings - 1`` steps of the Riccati recursion on
``(A_d, B_d, Q, R)`` (batched; the name keeps the doubling algorithm's count, which reaches
the same matrix). With ``doublings = 0``
``Qf = Q``. Non-finite or huge results (an unstable uncontrollable mode of the model) fall
back to ``Qf = Q`` for that instance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

#: target observation (upright, at rest) and its observation-space weights
X_TARGET = np.array([1.0, 0.0, 0.0])
W_OBS = np.diag([np.pi**2 / 4, 1.0, 0.1])
R_TORQUE = 0.001


class LatentModel(Protocol):
    """What the lifting needs from :class:`vcnode.models.predictor.Predictor`."""

    def encode(self, x: np.ndarray) -> np.ndarray: ...

    def decode(self, z: np.ndarray) -> np.ndarray: ...

    def decoder_jacobian(self, z: np.ndarray) -> np.ndarray: ...

    def decode_with_jacobian(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass
class LatentCost:
    """Latent quadratic cost: ``z_ref (nz,)``, ``Q (nz,nz)``, ``R (nu,nu)`` (raw torque)."""

    z_ref: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    method: str

    @property
    def nz(self) -> int:
        return int(self.z_ref.shape[0])


def _psd(M: np.ndarray) -> np.ndarray:
    M = 0.5 * (M + M.T)
    w, V = np.linalg.eigh(M)
    return (V * np.clip(w, 0.0, None)) @ V.T


def _ridge(Q: np.ndarray, ridge: float) -> np.ndarray:
    nz = len(Q)
    return Q + ridge * max(np.trace(Q), 1e-12) / nz * np.eye(nz)


def lift_cost(
    model: LatentModel,
    method: str = "jacobian",
    ridge: float = 1e-3,
    w_obs: np.ndarray = W_OBS,
    r: float = R_TORQUE,
    grid: int = 41,
) -> LatentCost:
    """Lift the task cost into latent space (see the module docstring).

    ``method``: ``"jacobian"`` (Q = Jᵀ W J at z_ref) or ``"fit"`` (least squares over a
    ``grid × grid`` state grid). Returns float64 arrays."""
    z_ref = np.asarray(model.encode(X_TARGET[None]), dtype=np.float64)[0]
    nz = z_ref.shape[0]
    if method == "jacobian":
        J = np.asarray(model.decoder_jacobian(z_ref[None].astype(np.float32)), dtype=np.float64)[0]
        Q = J.T @ np.asarray(w_obs, dtype=np.float64) @ J
    elif method == "fit":
        th, thd = np.meshgrid(np.linspace(-np.pi, np.pi, grid, endpoint=False), np.linspace(-8, 8, grid))
        th, thd = th.ravel(), thd.ravel()
        x = np.stack([np.cos(th), np.sin(th), thd], axis=1)
        dz = np.asarray(model.encode(x), dtype=np.float64) - z_ref
        target = th**2 + 0.1 * thd**2
        iu = np.triu_indices(nz)
        feats = dz[:, iu[0]] * dz[:, iu[1]] * np.where(iu[0] == iu[1], 1.0, 2.0)
        coef, *_ = np.linalg.lstsq(feats, target, rcond=None)
        Q = np.zeros((nz, nz))
        Q[iu] = coef
        Q = Q + np.triu(Q, 1).T
        Q = _psd(Q)
    else:
        raise ValueError(f"unknown cost lifting {method!r}; choose 'jacobian' or 'fit'")
    Q = _ridge(0.5 * (Q + Q.T), ridge)
    return LatentCost(z_ref=z_ref, Q=Q, R=np.array([[float(r)]]), method=method)


def riccati_terminal(
    A_d: np.ndarray,
    B_d: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    doublings: int = 5,
    max_ratio: float = 1e6,
) -> np.ndarray:
    """Terminal weights ``Qf (E, nz, nz)``: LQR cost-to-go of ``(A_d (E,nz,nz), B_d (E,nz,nu))``
    over ``2^doublings`` steps with stage cost ``zᵀQz + uᵀRu``, from ``2^doublings - 1`` steps
    of the Riccati recursion ``X ← Q + Aᵀ X A - Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A`` from ``X = Q``
    (what the doubling algorithm reaches in ``doublings`` steps; for a few controls the
    recursion needs only matrix products and nu × nu solves, so batched it is the faster of
    the two). Instances whose result is non-finite or exceeds ``max_ratio · ‖Q‖`` get
    ``Qf = Q``."""
    A = np.asarray(A_d, dtype=np.float64)
    B = np.asarray(B_d, dtype=np.float64)
    E, nz, _ = B.shape
    Qb = np.broadcast_to(np.asarray(Q, dtype=np.float64), (E, nz, nz))
    R = np.asarray(R, dtype=np.float64)
    X = Qb.copy()
    At, Bt = A.transpose(0, 2, 1), B.transpose(0, 2, 1)
    with np.errstate(all="ignore"):
        for _ in range(2 ** max(doublings, 0) - 1):
            XA = X @ A
            BtXA = Bt @ XA  # (E, nu, nz)
            gain = np.linalg.solve(R + Bt @ (X @ B), BtXA)  # (R + Bᵀ X B)⁻¹ Bᵀ X A
            X = Qb + At @ XA - np.einsum("eai,eaj->eij", BtXA, gain)
        X = 0.5 * (X + X.transpose(0, 2, 1))
    norm_q = np.linalg.norm(Qb, axis=(1, 2))
    bad = ~np.all(np.isfinite(X), axis=(1, 2))
    bad |= np.linalg.norm(np.nan_to_num(X), axis=(1, 2)) > max_ratio * norm_q
    X[bad] = Qb[bad]
    return X


def decoded_target(model: LatentModel) -> np.ndarray:
    """``(θ*, θ̇*)`` of ``decode(encode(upright at rest))``: the autoencoder's reading of the
    target, used as the zero of the Gauss–Newton residual so that the lifted target
    ``z* = encode(x*)`` has exactly zero cost (a round-trip bias, e.g. θ̇ read as -0.3 rad/s
    at rest, would otherwise move the optimum away from upright)."""
    z_star = np.asarray(model.encode(X_TARGET[None]), dtype=np.float32)
    x = np.asarray(model.decode(z_star), dtype=np.float64)[0]
    return np.array([np.arctan2(x[1], x[0]), x[2]])


def round_trip_target(model: LatentModel, obs: np.ndarray) -> np.ndarray:
    """Per-instance zeros ``(E, 2)`` of the Gauss–Newton residual: ``(θ, θ̇)`` of
    ``decode(encode(obs))`` minus those of ``obs (E, 3)`` itself, the autoencoder's round-trip
    error at the current state. Near upright it replaces :func:`decoded_target` (the error at
    the target) when the two differ: with it the lifted cost of ``encode(obs)`` is exactly
    the task cost of the observed state, so a state the decoder reads as nearer upright than
    it is (the shipped model reads θ = -0.07 rad as -0.03) is no longer held there. (At the
    target itself this is :func:`decoded_target` up to the last bit: the angle is wrapped.)"""
    obs = np.asarray(obs, dtype=np.float64)
    x = np.asarray(model.decode(np.asarray(model.encode(obs), dtype=np.float32)), dtype=np.float64)
    dth = np.arctan2(x[:, 1], x[:, 0]) - np.arctan2(obs[:, 1], obs[:, 0])
    return np.stack([(dth + np.pi) % (2 * np.pi) - np.pi, x[:, 2] - obs[:, 2]], axis=1)


def gauss_newton_factors(
    model: LatentModel,
    z_bar: np.ndarray,
    ridge: float = 1e-3,
    speed_weight: float = 0.1,
    target: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The task cost re-linearised along a predicted latent trajectory (Gauss–Newton), in
    factored form.

    ``θ² + 0.1 θ̇² = ‖r(x)‖²`` with the residual ``r = (wrap(θ - θ*), √0.1 (θ̇ - θ̇*))``,
    ``θ = atan2(sin, cos)`` and ``θ̇`` of the decoded observation and ``(θ*, θ̇*)`` =
    ``target`` (default :func:`decoded_target`; pass ``(0, 0)`` for the raw task cost; ``(E, 2)``
    gives each instance its own, ``(E, K, 2)`` each point, e.g. :func:`round_trip_target`).
    Around each ``z̄`` (``z_bar (E,K,nz)``):
    ``r(decode(z)) ≈ r̄ + J (z - z̄)`` with ``J = ∂r/∂x · ∂decode/∂z`` (2 × nz), so the stage
    cost is ``(z - z_t)ᵀ Q (z - z_t) + const`` with ``Q = JᵀJ + ρ I`` (``ρ`` the relative
    ridge ``ridge · tr(JᵀJ) / nz``) and the target ``z_t = z̄ - Jᵀ (J Jᵀ)⁻¹ r̄`` (the nearest
    latent where the linearised residual vanishes). At ``θ̄ = ±π`` the wrapped angle picks
    one way round, which starts a swing.
    Returns ``J (E,K,2,nz)``, ``ρ (E,K)``, ``z_t (E,K,nz)``, float64; :func:`gauss_newton_stage_costs`
    forms ``Q`` from them."""
    zb = np.asarray(z_bar, dtype=np.float64)
    E, K, nz = zb.shape
    flat = zb.reshape(-1, nz).astype(np.float32)
    x, Jd = model.decode_with_jacobian(flat)  # (M, 3), (M, 3, nz)
    x, Jd = np.asarray(x, dtype=np.float64), np.asarray(Jd, dtype=np.float64)
    c, sn, w = x[:, 0], x[:, 1], x[:, 2]
    rho = np.maximum(c**2 + sn**2, 1e-6)
    sw = np.sqrt(speed_weight)
    t0 = decoded_target(model) if target is None else np.asarray(target, dtype=np.float64)
    t0 = np.broadcast_to(t0[:, None] if t0.ndim == 2 else t0, (E, K, 2)).reshape(-1, 2)
    dth = np.arctan2(sn, c) - t0[:, 0]
    r = np.stack([(dth + np.pi) % (2 * np.pi) - np.pi, sw * (w - t0[:, 1])], axis=1)  # (M, 2)
    dr = np.zeros((len(x), 2, 3))
    dr[:, 0, 0], dr[:, 0, 1], dr[:, 1, 2] = -sn / rho, c / rho, sw
    J = dr @ Jd  # (M, 2, nz)
    ridge_k = ridge * np.maximum(np.einsum("mij,mij->m", J, J), 1e-12) / nz  # tr(JᵀJ) = ‖J‖²_F
    JJt = J @ J.transpose(0, 2, 1) + 1e-9 * np.eye(2)
    zt = flat.astype(np.float64) - (J.transpose(0, 2, 1) @ np.linalg.solve(JJt, r[:, :, None]))[:, :, 0]
    return J.reshape(E, K, 2, nz), ridge_k.reshape(E, K), zt.reshape(E, K, nz)


def energy_deficit(model: LatentModel, z: np.ndarray, accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pendulum's energy relative to upright at rest, of the decoded ``z (E, nz)``, and its
    gradient in z: ``h = θ̇² / (2a) + cos θ - 1`` (dimensionless: 0 upright at rest, -2 hanging
    down at rest; the energy ``θ̇²/2 + a cos θ`` over ``a``) with ``a = accel (E,)`` the
    identified gravity acceleration (rad/s², :func:`vcnode.mpc.heaviness.identified_gravity_acceleration`),
    ``cos θ = c / √(c² + s²)`` of the decoded ``(c, s, θ̇)``. Returns ``h (E,)``, ``∂h/∂z (E, nz)``."""
    x, Jd = model.decode_with_jacobian(np.asarray(z, dtype=np.float32))
    x, Jd = np.asarray(x, dtype=np.float64), np.asarray(Jd, dtype=np.float64)
    c, sn, w = x[:, 0], x[:, 1], x[:, 2]
    norm = np.sqrt(np.maximum(c**2 + sn**2, 1e-6))
    a = np.asarray(accel, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = w**2 / (2 * a) + c / norm - 1.0
        dh = np.stack([sn**2 / norm**3, -c * sn / norm**3, w / a], axis=1)  # (E, 3)
    return h, np.einsum("ei,ein->en", dh, Jd)


def add_energy_terminal(Qf: np.ndarray, z_f: np.ndarray, z_bar: np.ndarray, h: np.ndarray,
                        grad: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The terminal ``(z - z_f)ᵀ Qf (z - z_f)`` plus ``weight · (h + ∂h (z - z̄))²`` (the energy
    deficit of :func:`energy_deficit`, linearised at ``z̄``) as one quadratic ``(z - z_f')ᵀ Qf'
    (z - z_f')`` + const: ``Qf' = Qf + w ∂hᵀ∂h``, ``z_f' = Qf'⁻¹ (Qf z_f + w ∂hᵀ (∂h z̄ - h))``.
    ``Qf (E,nz,nz)`` positive definite, ``z_f, z_bar, grad (E,nz)``, ``h, weight (E,)``; an
    instance with weight 0 or a non-finite term keeps its ``Qf, z_f``."""
    w = np.where(np.isfinite(h) & np.all(np.isfinite(grad), axis=1), weight, 0.0)
    g = np.nan_to_num(grad)
    Q2 = w[:, None, None] * g[:, :, None] * g[:, None, :]
    Qn = Qf + Q2
    rhs = np.einsum("eij,ej->ei", Qf, z_f) + (w * (np.einsum("en,en->e", g, z_bar) - np.nan_to_num(h)))[:, None] * g
    return Qn, np.linalg.solve(Qn, rhs[..., None])[..., 0]


def factored_weights(J: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """``Q = JᵀJ + ρ I``: ``J (..., p, nz)``, ``ρ (...)`` -> ``(..., nz, nz)``."""
    Q = np.swapaxes(J, -1, -2) @ J
    nz = Q.shape[-1]
    diag = np.arange(nz)
    Q[..., diag, diag] += rho[..., None]  # in place: no (..., nz, nz) temporaries
    return Q


def gauss_newton_stage_costs(
    model: LatentModel,
    z_bar: np.ndarray,
    ridge: float = 1e-3,
    speed_weight: float = 0.1,
    target: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gauss_newton_factors` with the weights formed: ``Q (E,K,nz,nz)``, ``z_t (E,K,nz)``."""
    J, rho, zt = gauss_newton_factors(model, z_bar, ridge, speed_weight, target)
    return factored_weights(J, rho), zt


def move_terms(weight: np.ndarray, u_last: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Move suppression ``w Σ_{k=0}^{H-1} |u_k - u_{k-1}|²`` (u in N·m, ``u_{-1}`` the torque
    applied last) as terms of the condensed QP's ``½ UᵀPU + qᵀU`` over ``U = (u_0 … u_{H-1})``:
    ``(dP (e,H·nu,H·nu), dq (e,H·nu))`` with ``dP = 2w DᵀD`` (D the first-difference matrix)
    and ``dq = -2w u_{-1}`` on u_0. ``weight (e,)``, ``u_last (e,nu)``; the constant
    ``w |u_{-1}|²`` is left out (see :func:`move_cost`)."""
    w = np.asarray(weight, dtype=np.float64)
    u_last = np.asarray(u_last, dtype=np.float64)
    e, nu = u_last.shape
    D = np.eye(horizon) - np.eye(horizon, k=-1)  # (Du)_k = u_k - u_{k-1}, u_{-1} moved to q
    DtD = np.kron(D.T @ D, np.eye(nu))
    dP = 2.0 * w[:, None, None] * DtD[None]
    dq = np.zeros((e, horizon * nu))
    dq[:, :nu] = -2.0 * w[:, None] * u_last
    return dP, dq


def move_cost(weight: np.ndarray, u_last: np.ndarray, U: np.ndarray) -> np.ndarray:
    """``w Σ_k |u_k - u_{k-1}|²`` of plans ``U (e,H,nu)`` after ``u_last (e,nu)``, ``(e,)``."""
    steps = np.diff(np.concatenate([np.asarray(u_last, dtype=np.float64)[:, None], U], axis=1), axis=1)
    return np.asarray(weight, dtype=np.float64) * (steps ** 2).sum(axis=(1, 2))


def latent_box(
    model: LatentModel, max_speed: float = 8.0, margin: float = 0.1, grid: int = 73
) -> tuple[np.ndarray, np.ndarray]:
    """State bounds lifted through the encoder: the per-coordinate range of ``encode`` over
    admissible states (θ ∈ [-π, π), |θ̇| ≤ max_speed on a grid), widened by ``margin`` of
    the range on each side. Returns ``z_low, z_high (nz,)``."""
    th, thd = np.meshgrid(np.linspace(-np.pi, np.pi, grid, endpoint=False), np.linspace(-max_speed, max_speed, grid))
    x = np.stack([np.cos(th.ravel()), np.sin(th.ravel()), thd.ravel()], axis=1)
    z = np.asarray(model.encode(x), dtype=np.float64)
    lo, hi = z.min(axis=0), z.max(axis=0)
    pad = margin * (hi - lo)
    return lo - pad, hi + pad


__all__ = [
    "LatentCost", "LatentModel", "R_TORQUE", "W_OBS", "X_TARGET",
    "add_energy_terminal", "decoded_target", "energy_deficit", "factored_weights", "gauss_newton_factors", "gauss_newton_stage_costs", "latent_box", "lift_cost",
    "riccati_terminal", "round_trip_target",
]
