"""Exact derivatives of a collocation NLP (Hessian of the Lagrangian, constraint Jacobian,
gradient) assembled from one point's derivatives.

A collocation NLP evaluates the same nonlinear function at every mesh point and combines the
results with mildly nonlinear terms (linear defects scaled by the free duration, quadratic
costs)::

    Y[:, k] = point(s * w[index[:, k]])    k = 0..N-1     (dynamics residuals, rates, COM...)
    (f, g) = outer(w, Y, p)

CasADi's symbolic Hessian of the inlined graph costs minutes to build at 100 nodes (it
differentiates N copies of the point function); here the Lagrangian
``L = lam_f f + lam_g^T g`` is differentiated by the chain rule with the point function
differentiated once and mapped over the points::

    d2L/dw2 = Lo_ww + Lo_wY J + J^T Lo_Yw + J^T Lo_YY J + sum_k E_k^T d2(omega_k^T point)/dz2 E_k

``Lo(w, Y) = lam_f f + lam_g^T g`` (the outer Lagrangian, Y independent), ``omega = dLo/dY``,
``J = dY/dw`` (block-diagonal: each column of Y depends on its point's variables only) and
``E_k`` selects point k's variables; likewise ``dg/dw = G_w + G_Y J`` and
``df/dw = f_w + J^T f_Y``. The results are the same matrices (to rounding) as CasADi's
(``tests/collocation/test_hessian.py``), built in seconds instead of minutes.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["structured_derivatives"]


def _embedded(values: ca.MX, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> ca.MX:
    """Sparse MX matrix with ``values`` (a column of nonzeros) at (``rows``, ``cols``)."""
    order = np.lexsort((rows, cols))  # column-major nonzero order of the target
    sp = ca.Sparsity.triplet(shape[0], shape[1], rows[order].tolist(), cols[order].tolist())
    if sp.nnz() != len(rows):
        raise ValueError("structured_derivatives: two point entries map to the same place")
    return ca.sparsity_cast(values[order.tolist()], sp)


def _triplet(sp: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of a sparsity's nonzeros, in its nonzero order."""
    r, c = sp.get_triplet()
    return np.asarray(r, dtype=np.intp), np.asarray(c, dtype=np.intp)


def _global(local: np.ndarray, index_map: np.ndarray) -> np.ndarray:
    """Global indices of a mapped per-point matrix's nonzeros (point-major): ``local`` rows
    (or columns) of one point's nonzeros, ``index_map`` (local size, N)."""
    return index_map[local].T.ravel()


def checked_hessian_shift(value: float) -> float:
    """``value`` as a float if it can be added to a Hessian's diagonal (finite, >= 0), else a
    ValueError naming it."""
    if not (np.isfinite(value) and value >= 0.0):
        raise ValueError(f"hessian_shift must be finite and >= 0, got {value!r}")
    return float(value)


def structured_derivatives(
    point: ca.Function,
    index: np.ndarray,
    outer: ca.Function,
    n_w: int,
    n_p: int,
    n_g: int,
    scale: np.ndarray | None = None,
    jit: bool = False,
    hessian_shift: float = 0.0,
) -> dict[str, ca.Function]:
    """IPOPT's derivative functions for ``(f, g) = outer(w, Y, p)``,
    ``Y[:, k] = point(scale * w[index[:, k]])``: ``hess_lag`` (inputs ``x, p, lam_f,
    lam_g``; the upper triangle), ``jac_g`` (``x, p`` -> ``g, jac_g_x``) and ``grad_f``
    (``x, p`` -> ``f, grad_f_x``), the options of the same names of CasADi's IPOPT interface.

    ``point``: SX Function of one point's variables (nz,) -> (ny,), in the units ``scale``
    (nz,; default ones) turns ``w``'s into; ``index``: (nz, N) indices into ``w`` (n_w,),
    distinct across points and increasing down each column (so a point's upper triangle is
    the global one's); ``outer``: SX Function ``(w, Y (ny, N), p) -> (f, g)``. ``jit``: the
    point's Jacobian and Hessian compiled to C (:func:`histmuscle.jit.jit_function`: ~4x
    faster; about a minute to compile, once per model: the point function does not depend on
    the scaling or the mesh). ``hessian_shift``: added to every diagonal entry of ``hess_lag``
    (in ``w``'s units), a fixed Levenberg-Marquardt-like convexification (see
    :func:`histmuscle.collocation.solver.solve`).
    """
    hessian_shift = checked_hessian_shift(hessian_shift)
    nz, N = index.shape
    ny = point.size1_out(0)
    if point.size1_in(0) != nz:
        raise ValueError(
            f"structured_derivatives: point takes {point.size1_in(0)} "
            f"variables, index has {nz} rows"
        )
    if np.any(np.diff(index, axis=0) <= 0):
        raise ValueError("structured_derivatives: index must increase down each column")
    # the outer functions' derivatives in (w, vec(Y)) (SX, cheap: no point function inside)
    w, Y, p = ca.SX.sym("w", n_w), ca.SX.sym("Y", ny, N), ca.SX.sym("p", n_p)
    lf, lg = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", n_g)
    f, g = outer(w, Y, p)
    wy = ca.vertcat(w, ca.vec(Y))
    Lo = lf * f + ca.dot(lg, g)
    Ho, grad = ca.hessian(Lo, wy)
    outer_h = ca.Function(
        "outer_hess",
        [w, Y, p, lf, lg],
        [Ho[:n_w, :n_w], Ho[:n_w, n_w:], Ho[n_w:, n_w:], ca.reshape(grad[n_w:], ny, N)],
    )
    Go = ca.jacobian(g, wy)
    Fo = ca.gradient(f, wy)
    outer_j = ca.Function(
        "outer_jac", [w, Y, p], [f, g, Fo[:n_w], Fo[n_w:], Go[:, :n_w], Go[:, n_w:]]
    )
    # one point: Jacobian and omega-weighted Hessian, mapped over the points
    z, om = ca.SX.sym("z", nz), ca.SX.sym("omega", ny)
    y = point(z)
    Jp = ca.jacobian(y, z)
    Hp = ca.hessian(ca.dot(om, y), z)[0]
    jac_f = ca.Function("point_jac", [z], [y, Jp])
    hess_f = ca.Function("point_hess", [z, om], [Hp])
    if jit:
        from histmuscle.jit import jit_function

        jac_f, hess_f = jit_function(jac_f), jit_function(hess_f)
    jac_map, hess_map = jac_f.map(N), hess_f.map(N)
    # global positions of the mapped nonzeros, and the chain rule of w = scale * z
    s = np.ones(nz) if scale is None else np.asarray(scale, float)
    y_rows = np.arange(ny)[:, None] + ny * np.arange(N)[None, :]  # vec(Y) rows, (ny, N)
    jrl, jcl = _triplet(Jp.sparsity())
    hrl, hcl = _triplet(Hp.sparsity())
    jr, jc = _global(jrl, y_rows), _global(jcl, index)
    hr, hc = _global(hrl, index), _global(hcl, index)
    jac_factor = ca.DM(np.tile(s[jcl], N))
    hess_factor = ca.DM(np.tile(s[hrl] * s[hcl], N))

    x = ca.MX.sym("x", n_w)
    pm, lfm, lgm = ca.MX.sym("p", n_p), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
    Z = ca.reshape(x[index.ravel(order="F").tolist()], nz, N) * ca.repmat(ca.DM(s), 1, N)
    Ym, Jnz = jac_map(Z)
    J = _embedded(Jnz.nz[:] * jac_factor, jr, jc, (ny * N, n_w))
    # first derivatives
    fo, go, fw, fY, Gw, GY = outer_j(x, Ym, pm)
    jac_g = ca.Function(
        "nlp_jac_g", [x, pm], [go, Gw + ca.mtimes(GY, J)], ["x", "p"], ["g", "jac_g_x"]
    )
    grad_f = ca.Function(
        "nlp_grad_f", [x, pm], [fo, fw + ca.mtimes(J.T, fY)], ["x", "p"], ["f", "grad_f_x"]
    )
    # second derivatives
    Hww, HwY, HYY, Om = outer_h(x, Ym, pm, lfm, lgm)
    Hpts = _embedded(hess_map(Z, Om).nz[:] * hess_factor, hr, hc, (n_w, n_w))
    HwYJ = ca.mtimes(HwY, J)
    H = Hww + HwYJ + HwYJ.T + ca.mtimes(J.T, ca.mtimes(HYY, J)) + Hpts
    if hessian_shift:
        H = H + hessian_shift * ca.DM.eye(n_w)
    hess_lag = ca.Function(
        "nlp_hess_l",
        [x, pm, lfm, lgm],
        [ca.triu(H)],
        ["x", "p", "lam_f", "lam_g"],
        ["hess_gamma_x_x"],
    )
    return {"hess_lag": hess_lag, "jac_g": jac_g, "grad_f": grad_f}
