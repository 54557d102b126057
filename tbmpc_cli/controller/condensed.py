"""The nominal QP of both online laws in condensed form (inputs and θ only).

Per axis, the nominal model X̄_{i+1} = A X̄_i + B Ū_i is eliminated by the
prediction matrices X̄_i = Φ_i X̄_0 + Γ_i U (i = 1..N, U = [Ū_0..Ū_{N−1}]),
so that the QP has N (paper law) or N + 1 (tracking law: U and θ) decision
variables z and reads, in the form of DAQP and OSQP,

    minimise   ½ zᵀ H z + fᵀ z,            f  = F X̄_0 + F_r r
    subject to b_lo ≤ z_j ≤ b_hi,  j < m_s   (the inputs: Ū)
               b_lo ≤ G z ≤ b_hi            (the states X̄_1..X̄_{N−1} ∈ X̄ and the terminal set)
    with       b_hi = b_hi,0 + S X̄_0 + S_r r + L_λ λ,   b_lo = b_lo,0 + S X̄_0 + S_r r,

where r is the waypoint (position) and λ the terminal scaling of the paper
law (0 for tracking). Only f and the bounds change online; H and G are
constant, so a dual active-set solver factorises H once (Arnström, Bemporad
& Axehill, "A dual active-set solver for embedded quadratic programming
using recursive LDLᵀ updates", IEEE TAC 67(8), 2022).

Laws (paper symbols; X_r = [r, 0, 0], U_r = 0):

* ``paper`` — QP (10) of the paper: Σ_{i=1}^{N−1} ‖X̄_i − X_r‖²_Q + Σ_{i=0}^{N−1} ‖Ū_i‖²_R
  + ‖X̄_N − X_r‖²_P with X̄_N ∈ λ X̄f(0) ⊕ {X_r}.
* ``tracking`` — Limon et al. 2010, problem (13) (from Limon et al. 2008, eq. (7)):
  an artificial steady state (x̄_s, ū_s) = M_θ θ is a decision variable,
  Σ_{i=0}^{N−1} ‖X̄_i − x̄_s‖²_Q + ‖Ū_i − ū_s‖²_R + ‖X̄_N − x̄_s‖²_P + T (θ − r)²,
  with (X̄_N, θ) ∈ Ω_t (:mod:`tbmpc_cli.sets.tracking`). The constraints do
  not depend on r, so every admissible r keeps the QP feasible.

Every set is tightened by ``margin`` inside the QP; :meth:`CondensedQP.check`
tests a solution against the untightened sets (with ``tol``), by the exact
propagation G z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tbmpc_cli.core.design import LAWS, TubeDesign

#: what stands for ±∞ in the bound vectors (DAQP's and OSQP's own "infinity" are both 1e30)
INF = 1.0e30



@dataclass
class CondensedQP:
    """The QP of one law for one axis (module docstring); all arrays float64, row-major."""

    law: str
    N: int
    nz: int  # N (paper) or N + 1 (tracking)
    ms: int  # simple bounds on z[:ms] (= N: the inputs)
    H: np.ndarray  # (nz, nz), symmetric positive definite
    F: np.ndarray  # (nz, 3)
    Fr: np.ndarray  # (nz,)
    G: np.ndarray  # (m − ms, nz)
    S: np.ndarray  # (m, 3)
    Sr: np.ndarray  # (m,)
    Llam: np.ndarray  # (m,)
    b_lo0: np.ndarray  # (m,) with −INF for one-sided rows
    b_hi0: np.ndarray  # (m,)
    margin: float
    #: prediction matrices X̄_{1..N} = Φ X̄_0 + Γ U: (3N, 3), (3N, N)
    Phi: np.ndarray
    Gam: np.ndarray
    #: tracking: (x̄_s, ū_s) = M_θ θ, (4,); paper: zeros
    Mtheta: np.ndarray
    #: rows of the terminal constraint in the bound vectors: m − n_term .. m
    n_term: int
    #: the terminal rows in state form: lo ≤ Hterm X̄_N + Htheta θ ≤ hi (two-sided where Ω_t has both
    #: a row and its opposite; X̄f(0)'s rows of the paper law one-sided)
    Hterm: np.ndarray
    Htheta: np.ndarray

    @property
    def m(self) -> int:
        return self.ms + self.G.shape[0]

    # ------------------------------------------------------------------ online vectors

    def reference_terms(self, r: float, lam: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The parts of f, b_lo, b_hi that change with the reference: (F_r r, b_lo,0 + S_r r, b_hi,0 + S_r r + L_λ λ),
        b_lo clipped to ±INF (its one-sided rows stay −INF)."""
        lo = self.b_lo0 + self.Sr * r
        np.clip(lo, -INF, INF, out=lo)
        return self.Fr * r, lo, self.b_hi0 + self.Sr * r + self.Llam * lam

    def bounds(self, x0: np.ndarray, lo_r: np.ndarray, hi_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The QP's bound vectors at X̄_0 = x0 from the reference parts (:meth:`reference_terms`)."""
        off = self.S @ x0
        return lo_r + off, hi_r + off

    def check(self, z: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float = 1e-12) -> bool:
        """z is feasible for the untightened sets, given the QP's (tightened) bounds ``lo``, ``hi`` at
        the state it was solved for: every row within ``margin + tol`` of them. The rows are the exact
        propagation of the plan (G z = Γ U + …); one-sided rows carry −INF, which every finite value
        passes; NaN fails every comparison."""
        v = np.concatenate((z[: self.ms], self.G @ z))
        slack = self.margin + tol
        # the arrays' own .all() (the np.all wrapper costs a few µs per call on the step's path)
        return bool((v >= lo - slack).all() and (v <= hi + slack).all())

    def tail_prediction(self) -> tuple[np.ndarray, np.ndarray]:
        """Φ_{N−1} (3, 3) and Γ_{N−1}'s first N − 1 columns (3, N − 1): X̄_{N−1} = Φ_{N−1} X̄_0 + Γ_{N−1} U[:N−1],
        the state after the N − 1 tail moves of the fallback's shifted plan (the identity and no
        columns for N = 1)."""
        N = self.N
        if N == 1:
            return np.eye(3), np.zeros((3, 0))
        return self.Phi[3 * (N - 2) : 3 * (N - 1)], self.Gam[3 * (N - 2) : 3 * (N - 1), : N - 1]

    def terminal_input(self, z: np.ndarray, xN: np.ndarray, K: np.ndarray, r: float) -> float:
        """The terminal law at X̄_N: K (X̄_N − x̄_s) + ū_s (tracking, θ = z[N]) or K (X̄_N − X_r) (paper)."""
        if self.law == "tracking":
            th = float(z[self.N])
            return float(K @ (xN - self.Mtheta[:3] * th)) + float(self.Mtheta[3]) * th
        return float(K @ (xN - np.array([r, 0.0, 0.0])))


def prediction(A: np.ndarray, B: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Φ (3N, 3) and Γ (3N, N) with X̄_i = Φ_i X̄_0 + Γ_i U, i = 1..N (block row i − 1)."""
    n = A.shape[0]
    Phi = np.zeros((n * N, n))
    Gam = np.zeros((n * N, N))
    powers = [np.eye(n)]
    for i in range(N):
        powers.append(A @ powers[-1])
        Phi[n * i : n * i + n] = powers[i + 1]
        for j in range(i + 1):
            Gam[n * i : n * i + n, j] = (powers[i - j] @ B).ravel()
    return Phi, Gam


def condense(
    law: str, *, A: np.ndarray, B: np.ndarray, K: np.ndarray, Q: np.ndarray, R: float, P: np.ndarray, N: int,
    x_lo: np.ndarray, x_hi: np.ndarray, u_lo: float, u_hi: float, margin: float,
    Hf: np.ndarray | None = None, hf: np.ndarray | None = None,
    Homega: np.ndarray | None = None, homega: np.ndarray | None = None,
    Mtheta: np.ndarray | None = None, T: float = 0.0,
) -> CondensedQP:
    """Build the :class:`CondensedQP` of ``law`` (module docstring). The paper law needs the terminal
    set X̄f(0) = {H_f x ≤ h_f}; the tracking law needs Ω_t = {H_ω (x, θ) ≤ h_ω}, M_θ and T > 0."""
    if law not in LAWS:
        raise ValueError(f"unknown law {law!r} (expected one of {', '.join(LAWS)})")
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(3, 1)
    K = np.asarray(K, dtype=float).reshape(1, 3)
    Phi, Gam = prediction(A, B, N)
    track = law == "tracking"
    nz = N + 1 if track else N
    Mt = np.asarray(Mtheta, dtype=float).ravel() if track else np.zeros(4)

    # ---- cost as ‖E‖²_W with E = L z + M0 X̄_0 + Mr r
    if track:
        # E = [X̄_0 − x̄_s; …; X̄_N − x̄_s; Ū − ū_s 1; θ − r]
        Phi0 = np.vstack([np.eye(3), Phi])
        Gam0 = np.vstack([np.zeros((3, N)), Gam])
        ones_x = np.tile(Mt[:3], N + 1).reshape(-1, 1)
        L = np.block([
            [Gam0, -ones_x],
            [np.eye(N), -np.full((N, 1), Mt[3])],
            [np.zeros((1, N)), np.ones((1, 1))],
        ])
        M0 = np.vstack([Phi0, np.zeros((N + 1, 3))])
        Mr = np.r_[np.zeros(3 * (N + 1) + N), -1.0]
        w = np.r_[np.tile(np.diag(Q), N), np.diag(P), np.full(N, R), T]
        Wm = np.zeros((len(w), len(w)))
        Wm[np.diag_indices(len(w))] = w
        # Q and P enter as full blocks (P is not diagonal)
        Wm[3 * N : 3 * N + 3, 3 * N : 3 * N + 3] = P
        for i in range(N):
            Wm[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = Q
    else:
        # E = [X̄_1 − X_r; …; X̄_N − X_r; Ū]
        L = np.vstack([Gam, np.eye(N)])
        M0 = np.vstack([Phi, np.zeros((N, 3))])
        Mr = np.r_[-np.tile([1.0, 0.0, 0.0], N), np.zeros(N)]
        Wm = np.zeros((4 * N, 4 * N))
        for i in range(N - 1):
            Wm[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = Q
        Wm[3 * (N - 1) : 3 * N, 3 * (N - 1) : 3 * N] = P
        Wm[3 * N :, 3 * N :] = R * np.eye(N)
    H = 2.0 * L.T @ Wm @ L
    H = 0.5 * (H + H.T)
    F = 2.0 * L.T @ Wm @ M0
    Fr = 2.0 * L.T @ Wm @ Mr

    # ---- constraints: simple bounds on Ū, then X̄_1..X̄_{N−1} (two-sided box rows), then the terminal set
    rows_G, rows_S, rows_Sr, rows_L, lo0, hi0 = [], [], [], [], [], []
    pad = np.zeros((3 * (N - 1), nz - N))
    if N > 1:
        rows_G.append(np.hstack([Gam[: 3 * (N - 1)], pad]))
        rows_S.append(-Phi[: 3 * (N - 1)])
        rows_Sr.append(np.zeros(3 * (N - 1)))
        rows_L.append(np.zeros(3 * (N - 1)))
        lo0.append(np.tile(x_lo + margin, N - 1))
        hi0.append(np.tile(x_hi - margin, N - 1))
    GN, PhiN = Gam[3 * (N - 1) :], Phi[3 * (N - 1) :]
    if track:
        # Ω_t's rows come largely in opposite pairs (H_j = −H_i): each pair is one two-sided row
        # h_j ≥ −H_i w, H_i w ≤ h_i, which halves the rows the solver scans per iteration
        Hw, lo_w, hi_w = two_sided(np.asarray(Homega, dtype=float), np.asarray(homega, dtype=float))
        Hterm, Htheta = Hw[:, :3], Hw[:, 3]
        rows_G.append(np.hstack([Hterm @ GN, Htheta[:, None]]))
        rows_S.append(-Hterm @ PhiN)
        rows_Sr.append(np.zeros(len(hi_w)))
        rows_L.append(np.zeros(len(hi_w)))
        hi0.append(hi_w - margin)
        lo0.append(np.where(np.isfinite(lo_w), lo_w + margin, -INF))
    else:
        Hterm, hf_ = np.asarray(Hf, dtype=float), np.asarray(hf, dtype=float)
        Htheta = np.zeros(len(hf_))
        rows_G.append(Hterm @ GN)
        rows_S.append(-Hterm @ PhiN)
        rows_Sr.append(Hterm[:, 0].copy())  # + H_f X_r
        rows_L.append(hf_.copy())  # + λ h_f
        hi0.append(np.full(len(hf_), -margin))
        lo0.append(np.full(len(hf_), -INF))
    n_term = len(Htheta)
    G = np.vstack(rows_G)
    S = np.vstack([np.zeros((N, 3)), *rows_S])
    Sr = np.concatenate([np.zeros(N), *rows_Sr])
    Llam = np.concatenate([np.zeros(N), *rows_L])
    b_lo0 = np.concatenate([np.full(N, u_lo + margin), *lo0])
    b_hi0 = np.concatenate([np.full(N, u_hi - margin), *hi0])
    return CondensedQP(
        law=law, N=N, nz=nz, ms=N, H=H, F=F, Fr=Fr, G=G, S=S, Sr=Sr, Llam=Llam, b_lo0=b_lo0, b_hi0=b_hi0,
        margin=float(margin), Phi=Phi, Gam=Gam, Mtheta=Mt, n_term=n_term, Hterm=Hterm, Htheta=Htheta,
    )


def two_sided(H: np.ndarray, h: np.ndarray, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """{w | H w ≤ h} as rows lo ≤ H' w ≤ hi: a row whose opposite (−H_i, unit rows) is also in H
    becomes one two-sided row (lo = −h_j), the others keep lo = −∞. The set is the same."""
    H = np.asarray(H, dtype=float)
    used = np.zeros(len(h), dtype=bool)
    rows, lo, hi = [], [], []
    for i in range(len(h)):
        if used[i]:
            continue
        used[i] = True
        opp = np.flatnonzero(~used & np.all(np.abs(H + H[i]) <= tol, axis=1))
        rows.append(H[i])
        hi.append(h[i])
        if len(opp):
            used[opp[0]] = True
            lo.append(-h[opp[0]])
        else:
            lo.append(-np.inf)
    return np.array(rows), np.array(lo), np.array(hi)


def condense_design(d: TubeDesign) -> CondensedQP:
    """The nominal QP of the law of the tube design ``d`` (``d.law``, ``d.T``, the solver's margin)."""
    return condense(
        d.law, A=d.A, B=d.B, K=d.K, Q=d.Q, R=float(d.R[0, 0]), P=d.P, N=d.N,
        x_lo=d.x_lo, x_hi=d.x_hi, u_lo=d.u_lo, u_hi=d.u_hi, margin=d.solver.margin,
        Hf=d.Xf0.H, hf=d.Xf0.h, Homega=d.tracking.omega.H, homega=d.tracking.omega.h,
        Mtheta=d.tracking.Mtheta, T=d.T,
    )
