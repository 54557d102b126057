"""Identification of (A, B) by problem (12) of the paper (§4.2).

Problem (12)::

    minimise   Σ_k ‖W_k‖²,   W_k = X_{k+1} − A X_k − B U_k
    subject to A = [[1, a_xv, a_xφ], [0, a_v, a_vφ], [0, 0, a_φ]],  B = [b_x, b_v, b_φ]ᵀ,
               a_xv, a_xφ, a_vφ, b_x, b_v, b_φ ≥ 0,  0 ≤ a_v ≤ α,  0 ≤ a_φ ≤ β.

The cost is the sum of the squared residuals of the three state rows and every
coefficient appears in one row only, so (12) separates into three bounded
linear least-squares problems (docs/design.md §3)::

    row 1 (position):  x_{k+1} − x_k = a_xv v_k + a_xφ φ_k + b_x U_k
    row 2 (velocity):  v_{k+1}       = a_v  v_k + a_vφ φ_k + b_v U_k
    row 3 (tilt):      φ_{k+1}       = a_φ  φ_k            + b_φ U_k

**Trim** (``identification.hover_trim``, on by default): a real vehicle hovers with a tilt bias
(an IMU misalignment, a centre of gravity off the thrust axis) and flies in a steady wind, so
the data obey X⁺ = A X + B U + c_a + W with a constant c_a per axis a. Fitted without it, the
least-squares A and B are biased (a_vφ absorbs the bias). Each row therefore gets one free
intercept column per axis (unbounded, not part of (12)'s structure); A and B are then unbiased.
The intercepts are reported (``trim``: c_a per row, and the hover tilt −c_v / a_vφ they imply),
and they are **kept in W**: W_k = X_{k+1} − A X_k − B U_k is the residual of the model the
controller uses (without c), so W = conv{W_k} contains the trim and the tube's guarantee
(e⁺ = A_K e + W_k with W_k ∈ W, docs/design.md §3) holds as before; the cost is a W (and Z)
shifted by c. The law is not changed.

**b_v** (``identification.velocity_input``): the velocity row's input coefficient takes part of
the tilt's credit when the command predicts the tilt a few steps later (an attitude-loop lag);
:func:`identify` reports the split a_vφ/(gτ), b_v/(gτ) and the held-out n-step error with b_v
free and with b_v = 0, so the user can choose (``velocity_input: false`` fixes b_v = 0).

Each row ``min ‖Φ θ − y‖²  s.t.  0 ≤ θ ≤ θ_max`` is solved by
``scipy.optimize.lsq_linear`` (bounded-variable least squares, Stark & Parker
1995) on its QR-reduced form: with the thin QR factorisation Φ = Q R,
``‖Φθ − y‖² = ‖Rθ − Qᵀy‖² + (‖y‖² − ‖Qᵀy‖²)``, so the p×p problem
``min ‖Rθ − Qᵀy‖²`` has the same minimiser. R and Qᵀy are formed once per row
(:class:`Regression`) and reused for every (α, β) of the sweep; only the upper
bounds change.

Data: one-step pairs (X_k, U_k, X_{k+1}) pooled over the selected axes, where
samples k and k+1 are both valid and in the same segment
(:meth:`~tbmpc_cli.logs.dataset.Dataset.pairs`).

Held-out errors (:func:`split_by_segment`): the data are split by segment — with
five or more segments every fifth segment (the 5th, 10th, ...) is held out; with
two to four the last one is; a single segment is cut at 80 % of its usable
pairs and the tail is held out. The model is refitted on the training part
and evaluated on the held-out part: one-step RMS of W_k per state and the RMS
of the n-step (default 20) open-loop prediction error X_{k+n} − X̂_{k+n}, with
X̂_k = X_k and X̂_{j+1} = A X̂_j + B U_j, over every window of n usable pairs.
The model written to ``model.json`` is the fit on all the data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.optimize import lsq_linear

from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.logs.flags import why_unusable

#: fewer usable one-step pairs than this cannot identify 8 coefficients with any confidence
MIN_PAIRS = 30
#: largest condition number of a row's column-normalised regressor matrix
MAX_CONDITION = 1.0e8
#: default open-loop horizon of the held-out prediction error [steps]
HORIZON = 20

ROW_NAMES = ("position", "velocity", "tilt")
REGRESSORS: tuple[tuple[str, ...], ...] = (("v", "φ", "U"), ("v", "φ", "U"), ("φ", "U"))
PARAMETERS: tuple[tuple[str, ...], ...] = (("a_xv", "a_xφ", "b_x"), ("a_v", "a_vφ", "b_v"), ("a_φ", "b_φ"))


# --------------------------------------------------------------------------- the three rows


def row_data(X: np.ndarray, U: np.ndarray, Xn: np.ndarray, row: int) -> tuple[np.ndarray, np.ndarray]:
    """Regressors Φ (m×p) and target y (m,) of row ``row`` (0, 1, 2) of (12)."""
    if row == 0:
        return np.column_stack([X[:, 1], X[:, 2], U]), Xn[:, 0] - X[:, 0]
    if row == 1:
        return np.column_stack([X[:, 1], X[:, 2], U]), Xn[:, 1]
    return np.column_stack([X[:, 2], U]), Xn[:, 2]


def trim_columns(groups: np.ndarray | None, n_groups: int) -> np.ndarray:
    """(m, n_groups) indicator columns of the trim intercepts (one per axis); (m, 0) without trim."""
    if groups is None or n_groups == 0:
        return np.zeros((0 if groups is None else len(groups), 0))
    return (groups[:, None] == np.arange(n_groups)[None, :]).astype(float)


def row_upper(row: int, alpha: float, beta: float, velocity_input: bool = True) -> np.ndarray:
    """Upper bounds θ_max of row ``row``: a_v ≤ α (row 2), a_φ ≤ β (row 3), b_v = 0 without
    ``velocity_input``, else +∞ (lower bounds 0)."""
    upper = np.full(len(PARAMETERS[row]), np.inf)
    if row == 1:
        upper[0] = alpha
        if not velocity_input:
            upper[2] = 0.0
    elif row == 2:
        upper[0] = beta
    return upper


def check_excitation(Phi: np.ndarray, row: int, where: str) -> float:
    """Condition number of the column-normalised Φ; :class:`IdentError` when it is not excited."""
    names = REGRESSORS[row]
    norms = np.linalg.norm(Phi, axis=0)
    scale = max(1.0, float(np.max(norms)))
    for name, nrm in zip(names, norms):
        if nrm <= 1e-12 * scale:
            raise IdentError(
                f"{where}: regressor {name} of row {row + 1} ({ROW_NAMES[row]}) of (12) is zero in every usable sample; "
                "the data have no excitation — fly with varied commands (steps, doublets, chirps)"
            )
    Phis = Phi / norms
    _, sv, vt = np.linalg.svd(Phis, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
    if not cond <= MAX_CONDITION:
        combo = " ".join(f"{c:+.2f}·{n}" for c, n in zip(vt[-1], names) if abs(c) > 0.05).lstrip("+")
        raise IdentError(
            f"{where}: regressors {', '.join(names)} of row {row + 1} ({ROW_NAMES[row]}) of (12) are (nearly) collinear "
            f"(condition number {cond:.3g} > {MAX_CONDITION:.0e}; {combo} ≈ 0 in the data): the data are not exciting "
            "enough — fly with commands that vary independently of the state (steps, doublets, chirps)"
        )
    return cond


@dataclass(frozen=True)
class ReducedRow:
    """One row of (12) in QR-reduced form (see the module docstring), with ``n_trim`` free intercept
    columns appended after the p model regressors (θ = [model coefficients, trim intercepts])."""

    Phi: np.ndarray  # (m, p + n_trim)
    y: np.ndarray  # (m,)
    R: np.ndarray  # (p + n_trim, p + n_trim)
    qty: np.ndarray  # (p + n_trim,)
    condition: float
    n_trim: int = 0

    @classmethod
    def build(cls, Phi: np.ndarray, y: np.ndarray, row: int, where: str, trim: np.ndarray | None = None) -> "ReducedRow":
        cond = check_excitation(Phi, row, where)
        n_trim = 0 if trim is None else trim.shape[1]
        full = Phi if n_trim == 0 else np.hstack([Phi, trim])
        Q, R = np.linalg.qr(full, mode="reduced")
        return cls(Phi=full, y=y, R=R, qty=Q.T @ y, condition=cond, n_trim=n_trim)

    @property
    def p(self) -> int:
        """Number of model coefficients of the row (without the trim intercepts)."""
        return self.Phi.shape[1] - self.n_trim

    def solve(self, upper: np.ndarray) -> np.ndarray:
        """The minimiser θ of ‖Φθ − y‖² over 0 ≤ θ_model ≤ upper, the trim intercepts free
        (BVLS on the reduced problem)."""
        lower = np.concatenate([np.zeros(len(upper)), np.full(self.n_trim, -np.inf)])
        return bounded_lsq(self.R, self.qty, np.concatenate([upper, np.full(self.n_trim, np.inf)]), lower)

    def residual(self, theta: np.ndarray) -> np.ndarray:
        """W_k of this row for the model coefficients of θ, the trim kept in it (module docstring)."""
        return self.y - self.Phi[:, :self.p] @ theta[:self.p]

    def trim(self, theta: np.ndarray) -> np.ndarray:
        """The row's trim intercepts (one per axis)."""
        return theta[self.p:]


def solve_direct(Phi: np.ndarray, y: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The same row problem solved on the full m×p data (no reduction): the straightforward path."""
    return bounded_lsq(Phi, y, upper)


def bounded_lsq(M: np.ndarray, b: np.ndarray, upper: np.ndarray, lower: np.ndarray | None = None) -> np.ndarray:
    """argmin ‖M θ − b‖² over lower <= θ <= upper (lower 0 by default) by ``lsq_linear`` (BVLS); an entry
    with lower = upper = 0 is fixed at 0."""
    lower = np.zeros(len(upper)) if lower is None else lower
    theta = np.zeros(len(upper))
    free = upper > lower
    if free.any():
        res = lsq_linear(M[:, free], b, bounds=(lower[free], upper[free]), method="bvls", tol=1e-14, max_iter=200)
        theta[free] = np.clip(res.x, lower[free], upper[free])
    return theta


def assemble(theta: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the structure of (12) from the three rows' coefficients."""
    t1, t2, t3 = theta
    A = np.array([[1.0, t1[0], t1[1]], [0.0, t2[0], t2[1]], [0.0, 0.0, t3[0]]])
    B = np.array([[t1[2]], [t2[2]], [t3[1]]])
    return A, B


@dataclass(frozen=True)
class Regression:
    """The three reduced rows of (12) for one pool of one-step pairs."""

    rows: tuple[ReducedRow, ReducedRow, ReducedRow]
    n_pairs: int
    #: b_v free (True) or fixed at 0
    velocity_input: bool = True

    @classmethod
    def from_pairs(cls, X: np.ndarray, U: np.ndarray, Xn: np.ndarray, where: str = "data", *,
                   groups: np.ndarray | None = None, velocity_input: bool = True) -> "Regression":
        """The three rows of the pairs; ``groups`` (m,) the axis index of each pair gives each row one
        trim intercept per axis (None: no trim)."""
        m = len(U)
        if m < MIN_PAIRS:
            raise IdentError(
                f"{where}: only {m} usable one-step pairs (both samples valid, same segment); at least {MIN_PAIRS} "
                "are needed — record a longer flight or check why samples are flagged"
            )
        n_groups = 0 if groups is None else int(groups.max()) + 1
        trim = trim_columns(groups, n_groups) if n_groups else None
        rows = tuple(ReducedRow.build(*row_data(X, U, Xn, r), r, where, trim) for r in range(3))
        return cls(rows=rows, n_pairs=m, velocity_input=velocity_input)  # type: ignore[arg-type]

    @classmethod
    def from_dataset(cls, ds: Dataset, axes: Sequence[str], *, trim: bool = True,
                     velocity_input: bool = True, where: str | None = None) -> "Regression":
        """The rows of the usable pairs of ``axes`` (pooled), with one trim intercept per axis when ``trim``."""
        X, U, Xn = usable_pairs(ds, axes)
        return cls.from_pairs(X, U, Xn, where or str(ds.path or "dataset"),
                              groups=pair_axes(ds, axes) if trim else None, velocity_input=velocity_input)

    def solve(self, row: int, alpha: float, beta: float) -> np.ndarray:
        return self.rows[row].solve(row_upper(row, alpha, beta, self.velocity_input))

    def fit(self, alpha: float, beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, W) for the bounds (α, β); W (m×3) are the residuals W_k of (12), trim kept."""
        A, B, W, _ = self.fit_with_trim(alpha, beta)
        return A, B, W

    def fit_with_trim(self, alpha: float, beta: float,
                      theta: Sequence[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, W, c) with c (n_axes × 3) the trim intercepts per axis and row (zeros without trim);
        ``theta``: the rows' solutions for (α, β) when already solved."""
        theta = [self.solve(r, alpha, beta) for r in range(3)] if theta is None else theta
        A, B = assemble(theta)
        W = np.column_stack([self.rows[r].residual(theta[r]) for r in range(3)])
        c = np.column_stack([self.rows[r].trim(theta[r]) for r in range(3)]) if self.rows[0].n_trim else np.zeros((0, 3))
        return A, B, W, c


# --------------------------------------------------------------------------- data handling


def usable_pairs(ds: Dataset, axes: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pooled one-step pairs; :class:`IdentError` when every sample is flagged."""
    where = str(ds.path or "dataset")
    if not ds.valid.any():
        flags = ds.extra.get("flags")
        why = why_unusable(flags.astype(np.int64)) if flags is not None and flags.shape == ds.valid.shape else None
        raise IdentError(
            f"{where}: all {len(ds.valid)} samples are flagged not usable (key 'valid'"
            + (f": {why})" if why else "; the dataset records no flags)") + "; nothing to identify"
        )
    return ds.pairs(axes)


def pair_axes(ds: Dataset, axes: Sequence[str]) -> np.ndarray:
    """(m,) the index in ``axes`` of each pooled pair of :meth:`Dataset.pairs` (the trim's groups)."""
    n = int(ds.pair_mask().sum())
    return np.repeat(np.arange(len(axes)), n)


def split_by_segment(ds: Dataset) -> tuple[Dataset, Dataset, str]:
    """(training, held-out, description): the split of the module docstring."""
    pm = ds.pair_mask()
    seg = ds.segment.copy()
    order = list(dict.fromkeys(seg[:-1][pm].tolist()))
    if len(order) >= 5:
        held = set(order[4::5])
        text = f"every 5th of {len(order)} segments held out ({len(held)})"
    elif len(order) >= 2:
        held = {order[-1]}
        text = f"last of {len(order)} segments held out"
    elif len(order) == 1:
        idx = np.flatnonzero(pm)
        cut = int(idx[int(0.8 * len(idx))]) + 1
        new = int(seg.max()) + 1
        seg[cut:][seg[cut:] == order[0]] = new
        held = {new}
        text = "one segment: last 20 % of its pairs held out"
    else:
        held, text = set(), "no usable pairs"
    val = np.isin(seg, list(held))

    def part(mask: np.ndarray) -> Dataset:
        return Dataset(t=ds.t, segment=seg, valid=ds.valid & mask, X=ds.X, U=ds.U, tau=ds.tau, path=ds.path)

    return part(~val), part(val), text


def prediction_rms(ds: Dataset, axes: Sequence[str], A: np.ndarray, B: np.ndarray, n: int,
                   trim: np.ndarray | None = None) -> tuple[np.ndarray | None, int]:
    """RMS per state of the n-step open-loop prediction error over every window of n usable pairs;
    ``trim`` (n_axes × 3) adds each axis's intercept to every predicted step."""
    pm = ds.pair_mask().astype(int)
    if len(pm) < n:
        return None, 0
    ok = np.convolve(pm, np.ones(n, dtype=int), mode="valid") == n
    starts = np.flatnonzero(ok)
    if len(starts) == 0:
        return None, 0
    errs = []
    for i, a in enumerate(axes):
        Xa, Ua = ds.X[a], ds.U[a]
        c = np.zeros(3) if trim is None or len(trim) == 0 else trim[i]
        xh = Xa[starts].copy()
        for j in range(n):
            xh = xh @ A.T + Ua[starts + j][:, None] * B.T + c
        errs.append(Xa[starts + n] - xh)
    e = np.vstack(errs)
    return np.sqrt(np.mean(e**2, axis=0)), len(e)


def rms(W: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(W**2, axis=0))


def residuals(ds: Dataset, axes: Sequence[str], A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """W_k = X_{k+1} − A X_k − B U_k (m×3) over the usable pairs of ``axes``."""
    X, U, Xn = usable_pairs(ds, axes)
    return Xn - X @ A.T - U[:, None] * B.reshape(1, 3)


# --------------------------------------------------------------------------- the stage


@dataclass(frozen=True)
class Validation:
    split: str
    n_train_pairs: int
    n_pairs: int
    one_step_rms: np.ndarray
    horizon: int
    n_windows: int
    multi_step_rms: np.ndarray | None

    def summary(self) -> dict[str, Any]:
        return {
            "split": self.split,
            "n_train_pairs": self.n_train_pairs,
            "n_pairs": self.n_pairs,
            "one_step_rms": self.one_step_rms.tolist(),
            "horizon": self.horizon,
            "n_windows": self.n_windows,
            "multi_step_rms": None if self.multi_step_rms is None else self.multi_step_rms.tolist(),
        }


@dataclass
class Identification:
    model: LinearModel
    W: np.ndarray  # residuals (m, 3)
    axes: list[str]
    active: list[str]
    condition: tuple[float, ...]
    validation: Validation | None
    notes: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        m = self.model
        return {
            "tau": m.tau,
            "alpha": m.alpha,
            "beta": m.beta,
            "A": m.A.tolist(),
            "B": m.B.ravel().tolist(),
            "n_samples": m.n_samples,
            "axes": self.axes,
            "residual_rms": m.residual_rms.tolist() if m.residual_rms is not None else None,
            "active_bounds": self.active,
            "condition": list(self.condition),
            "validation": None if self.validation is None else self.validation.summary(),
            "notes": self.notes,
        }


def active_bounds(theta: Sequence[np.ndarray], alpha: float, beta: float, tol: float = 1e-9) -> list[str]:
    """Coefficients of (12) that sit on a bound, e.g. ``["a_v = α", "b_x = 0"]``."""
    out = []
    for r, th in enumerate(theta):
        up = row_upper(r, alpha, beta)
        for name, val, hi in zip(PARAMETERS[r], th, up):
            if val <= tol:
                out.append(f"{name} = 0")
            elif np.isfinite(hi) and val >= hi - tol:
                out.append(f"{name} = {'α' if r == 1 else 'β'}")
    return out


def identify(
    ds: Dataset,
    *,
    alpha: float = 1.0,
    beta: float = 1.0,
    axes: Sequence[str] | None = None,
    horizon: int = HORIZON,
    trim: bool = True,
    velocity_input: bool = True,
) -> Identification:
    """Solve (12) on ``ds`` (pooled ``axes``, default all) with the bounds α_id = ``alpha`` on a_v and
    β_id = ``beta`` on a_φ; with ``trim`` one free intercept per axis and row (module docstring, kept in
    W); ``velocity_input`` False fixes b_v = 0.

    Parameters
    ----------
    ds : the dataset (states in the control frame, tbmpc_cli.core.frames).
    alpha, beta : α_id, β_id in [0, 1].
    axes : the axes pooled (default: all of the dataset's).
    horizon : n of the held-out n-step prediction error.
    trim, velocity_input : see above.

    Returns
    -------
    Identification : the model (``model.extra`` carries the coefficients, the trim, the b_v report and
    the held-out errors), the residuals W_k and notes.
    """
    for name, val in (("α_id (alpha)", alpha), ("β_id (beta)", beta)):
        if not 0.0 <= val <= 1.0:
            raise IdentError(f"{name} = {val:g}: must be in [0, 1] (an upper bound on a diagonal entry of A)")
    axes = list(axes or ds.axes)
    where = str(ds.path or "dataset")
    reg = Regression.from_dataset(ds, axes, trim=trim, velocity_input=velocity_input, where=where)
    theta = [reg.solve(r, alpha, beta) for r in range(3)]
    A, B, W, c = reg.fit_with_trim(alpha, beta, theta)
    notes: list[str] = []
    validation = _validate(ds, axes, alpha, beta, horizon, notes, trim=trim, velocity_input=velocity_input)
    active = active_bounds(theta, alpha, beta)
    coeffs = {n: float(v) for r in range(3) for n, v in zip(PARAMETERS[r], theta[r])}
    extra: dict[str, Any] = {"axes": axes, "coefficients": coeffs, "active_bounds": active,
                             "frame": "control (a fixed yaw, log.control_yaw)"}
    extra["trim"] = trim_report(A, c, W, axes) if trim else {"enabled": False}
    extra["velocity_input"] = _velocity_input_report(ds, axes, A, B, alpha, beta, horizon, trim, velocity_input,
                                                     validation)
    if validation is not None:
        extra["validation"] = validation.summary()
    model = LinearModel(
        tau=ds.tau, A=A, B=B, alpha=alpha, beta=beta, n_samples=reg.n_pairs, residual_rms=rms(W), extra=extra
    )
    return Identification(
        model=model,
        W=W,
        axes=axes,
        active=active,
        condition=tuple(row.condition for row in reg.rows),
        validation=validation,
        notes=notes,
    )


#: standard gravity, for the report's a_vφ/(gτ) and b_v/(gτ) [m/s²]
GRAVITY = 9.80665


def trim_report(A: np.ndarray, c: np.ndarray, W: np.ndarray, axes: Sequence[str]) -> dict[str, Any]:
    """What the trim intercepts c (n_axes × 3) mean: per axis c per row, the hover tilt −c_v / a_vφ
    they imply (the tilt at which the model's velocity stays constant at v = 0, U = 0), and the shift
    of W they make relative to W's half-width per state (the trim is kept in W)."""
    half = np.maximum((W.max(axis=0) - W.min(axis=0)) / 2, 1e-300) if len(W) else np.ones(3)
    out: dict[str, Any] = {"enabled": True, "kept_in_W": True, "per_axis": {}}
    for i, a in enumerate(axes):
        ci = c[i] if len(c) > i else np.zeros(3)
        out["per_axis"][a] = {
            "c": [float(v) for v in ci],
            "hover_tilt_rad": float(-ci[1] / A[1, 2]) if A[1, 2] > 0 else None,
            "shift_over_W_half_width": [float(abs(v) / h) for v, h in zip(ci, half)],
        }
    return out


def _velocity_input_report(ds: Dataset, axes: list[str], A: np.ndarray, B: np.ndarray, alpha: float, beta: float,
                           horizon: int, trim: bool, velocity_input: bool,
                           validation: Validation | None = None) -> dict[str, Any]:
    """How the tilt's credit splits between a_vφ and b_v (both over gτ), and the held-out n-step error
    with b_v free and with b_v = 0 (the split of :func:`split_by_segment`), so the user can choose; the
    model's own case is ``validation``'s error when it has one (the same fit, not made again)."""
    gt = GRAVITY * ds.tau
    out: dict[str, Any] = {"b_v_free": velocity_input, "a_vphi_over_g_tau": float(A[1, 2] / gt),
                           "b_v_over_g_tau": float(B[1, 0] / gt), "horizon": horizon}
    train, val, _ = split_by_segment(ds)
    for label, free in (("b_v_free", True), ("b_v_zero", False)):
        if free == velocity_input and validation is not None and validation.horizon == horizon:
            multi = validation.multi_step_rms
            out[f"multi_step_rms_{label}"] = None if multi is None else multi.tolist()
            continue
        try:
            reg = Regression.from_dataset(train, axes, trim=trim, velocity_input=free, where="training part")
        except IdentError:
            out[f"multi_step_rms_{label}"] = None
            continue
        A_, B_, _, c_ = reg.fit_with_trim(alpha, beta)
        multi, _ = prediction_rms(val, axes, A_, B_, horizon, c_)
        out[f"multi_step_rms_{label}"] = None if multi is None else multi.tolist()
    return out


def _validate(ds: Dataset, axes: list[str], alpha: float, beta: float, horizon: int, notes: list[str], *,
              trim: bool = True, velocity_input: bool = True) -> Validation | None:
    train, val, text = split_by_segment(ds)
    try:
        reg = Regression.from_dataset(train, axes, trim=trim, velocity_input=velocity_input, where="training part")
    except IdentError as err:
        notes.append(f"no held-out errors: the training part cannot be identified ({err})")
        return None
    A, B, _, c = reg.fit_with_trim(alpha, beta)
    Xv, Uv, Xnv = val.pairs(axes)
    if len(Uv) == 0:
        notes.append("no held-out errors: the held-out part has no usable pairs")
        return None
    cv = c[pair_axes(val, axes)] if len(c) else 0.0
    one = rms(Xnv - Xv @ A.T - Uv[:, None] * B.reshape(1, 3) - cv)
    multi, nwin = prediction_rms(val, axes, A, B, horizon, c)
    if multi is None:
        notes.append(f"no {horizon}-step error: no held-out window of {horizon} consecutive usable pairs")
    return Validation(
        split=text,
        n_train_pairs=reg.n_pairs,
        n_pairs=len(Uv),
        one_step_rms=one,
        horizon=horizon,
        n_windows=nwin,
        multi_step_rms=multi,
    )
