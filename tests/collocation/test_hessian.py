"""The structured derivatives (Hessian of the Lagrangian, Jacobian, gradient) against
CasADi's symbolic derivatives of the inlined graph."""

from __future__ import annotations

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from histmuscle.collocation.hessian import structured_derivatives  # noqa: E402


def _reference(problem: dict) -> dict[str, ca.Function]:
    """CasADi's derivatives of the inlined problem, in IPOPT's form."""
    w, p, f, g = problem["x"], problem["p"], problem["f"], problem["g"]
    lf, lg = ca.SX.sym("lf"), ca.SX.sym("lg", g.numel())
    H = ca.hessian(lf * f + ca.dot(lg, g), w)[0]
    return {
        "hess_lag": ca.Function("ref_h", [w, p, lf, lg], [ca.triu(H)]),
        "jac_g": ca.Function("ref_j", [w, p], [g, ca.jacobian(g, w)]),
        "grad_f": ca.Function("ref_g", [w, p], [f, ca.gradient(f, w)]),
    }


def compare_derivatives(
    ours: dict, ref: dict, n_w: int, n_p: int, n_g: int, w0: np.ndarray | None = None, seed: int = 0
) -> float:
    """Largest difference (relative to the largest entry) over the three derivative
    functions and all their outputs at random points (near ``w0`` if given)."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(2):
        w = rng.normal(size=n_w) if w0 is None else w0 + 0.01 * rng.normal(size=n_w)
        x = {
            "hess_lag": [w, rng.normal(size=n_p), rng.normal(), rng.normal(size=n_g)],
            "jac_g": [w, rng.normal(size=n_p)],
        }
        x["grad_f"] = x["jac_g"]
        for k in ("hess_lag", "jac_g", "grad_f"):
            for a, b in zip(ours[k].call(x[k]), ref[k].call(x[k]), strict=True):
                a, b = np.array(ca.densify(a)), np.array(ca.densify(b))
                worst = max(
                    worst,
                    float(
                        np.max(np.abs(a - b), initial=0.0)
                        / max(np.max(np.abs(b), initial=0.0), 1e-300)
                    ),
                )
    return worst


def test_toy_collocation_lagrangian() -> None:
    """A nonlinear point function, a free duration multiplying its outputs (bilinear), a
    quadratic of the outputs and a parameter: every term of the chain rule is exercised."""
    N, nz = 5, 3
    z = ca.SX.sym("z", nz)
    point = ca.Function(
        "point", [z], [ca.vertcat(ca.sin(z[0] * z[1]), z[1] ** 2 * ca.exp(z[2]), z[0] * z[2] ** 3)]
    )
    n_w = 1 + nz * N
    # block-major layout as in the jump NLP: T, then each variable's N values
    index = 1 + np.arange(nz)[:, None] * N + np.arange(N)[None, :]
    w, Y, p = ca.SX.sym("w", n_w), ca.SX.sym("Y", 3, N), ca.SX.sym("p", 1)
    T = w[0]
    f = T * ca.sumsqr(Y[0, :]) + p * ca.sumsqr(w) + Y[2, N - 1] ** 2
    g = ca.vertcat(ca.vec(Y[1, 1:] - Y[1, :-1] - T * Y[2, 1:]), Y[0, 2] * w[3])
    outer = ca.Function("outer", [w, Y, p], [f, g])
    Z = ca.reshape(w[index.ravel(order="F").tolist()], nz, N)
    fi, gi = outer(w, point.map(N)(Z), p)
    ng = int(g.numel())
    ours = structured_derivatives(point, index, outer, n_w, 1, ng)
    ref = _reference({"x": w, "p": p, "f": fi, "g": gi})
    assert compare_derivatives(ours, ref, n_w, 1, ng) < 1e-12


def test_hessian_shift_adds_to_the_diagonal_only() -> None:
    """``hessian_shift``: the Hessian of the Lagrangian plus the shift on every diagonal
    entry (also where the Hessian has none), the Jacobian and gradient unchanged; a negative
    or NaN shift is refused."""
    N, nz = 4, 2
    z = ca.SX.sym("z", nz)
    point = ca.Function("point", [z], [ca.vertcat(z[0] * ca.exp(z[1]), z[1] ** 3)])
    n_w = nz * N + 1  # the last variable enters linearly only: no Hessian entry of its own
    index = np.arange(nz)[:, None] * N + np.arange(N)[None, :]
    w, Y, p = ca.SX.sym("w", n_w), ca.SX.sym("Y", 2, N), ca.SX.sym("p", 1)
    outer = ca.Function(
        "outer", [w, Y, p], [ca.sumsqr(Y) + p * w[-1], ca.vec(Y[1, 1:] - Y[0, :-1]) - w[-1]]
    )
    Z = ca.reshape(w[index.ravel(order="F").tolist()], nz, N)
    fi, gi = outer(w, point.map(N)(Z), p)
    ng = int(gi.numel())
    shift = 0.37
    ours = structured_derivatives(point, index, outer, n_w, 1, ng, hessian_shift=shift)
    ref = _reference({"x": w, "p": p, "f": fi, "g": gi})
    args = ref["hess_lag"].sx_in()
    ref["hess_lag"] = ca.Function(
        "ref_shifted", args, [ref["hess_lag"](*args) + shift * ca.DM.eye(n_w)]
    )
    assert compare_derivatives(ours, ref, n_w, 1, ng) < 1e-12
    for bad in (-1e-3, float("nan")):
        with pytest.raises(ValueError, match="hessian_shift must be finite and >= 0"):
            structured_derivatives(point, index, outer, n_w, 1, ng, hessian_shift=bad)


def _small_jump(scheme: str):
    from histmuscle.collocation.guess import consistent_guess, guess_reference
    from histmuscle.collocation.model import CollocationModel
    from histmuscle.collocation.symmetric import SymmetricCollocationModel
    from histmuscle.collocation.transcription import build_jump, mesh_of
    from histmuscle.model.posture import standing_posture

    cm = SymmetricCollocationModel(CollocationModel("hill"))
    N = mesh_of(5, scheme).n_points
    ug = np.tile(np.linspace(0.05, 0.6, N)[None, :], (13, 1))
    g = consistent_guess(cm, ug, 0.4, standing_posture(), scheme=scheme)
    return build_jump(
        cm, 5, guess=g, scheme=scheme, track=guess_reference(g), predictive=True, takeoff_grf_N=30.0
    )


@pytest.mark.parametrize("scheme", ["first_order", "radau2"])
def test_jump_nlp_derivatives_equal_casadis(scheme) -> None:
    """The predictive jump NLP with its tracking term and take-off constraint (symmetric
    model, 5 nodes, scaled variables): every derivative IPOPT uses equals CasADi's to
    rounding."""
    nlp = _small_jump(scheme)
    n_w, n_g = int(nlp.problem["x"].numel()), int(nlp.problem["g"].numel())
    worst = compare_derivatives(nlp.derivatives(), _reference(nlp.problem), n_w, 1, n_g, w0=nlp.w0)
    assert worst < 1e-12


@pytest.mark.slow
def test_compiled_point_derivatives_equal_the_virtual_machines(monkeypatch, tmp_path) -> None:
    """``jit``: the point derivatives compiled to C (~2 min, into a temporary cache) give the
    same derivatives, and the working directory stays clean."""
    import os

    monkeypatch.setenv("HISTMUSCLE_JIT_CACHE", str(tmp_path / "cache"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    nlp = _small_jump("radau2")
    n_w, n_g = int(nlp.problem["x"].numel()), int(nlp.problem["g"].numel())
    assert (
        compare_derivatives(nlp.derivatives(jit=True), nlp.derivatives(), n_w, 1, n_g, w0=nlp.w0)
        < 1e-12
    )
    assert os.listdir(work) == []


def test_bad_index_is_refused() -> None:
    z = ca.SX.sym("z", 2)
    point = ca.Function("point", [z], [z[0] * z[1]])
    w, Y, p = ca.SX.sym("w", 4), ca.SX.sym("Y", 1, 2), ca.SX.sym("p", 0)
    outer = ca.Function("outer", [w, Y, p], [ca.sum2(Y), w[0]])
    with pytest.raises(ValueError, match="increase down each column"):
        structured_derivatives(point, np.array([[1, 0], [0, 3]]), outer, 4, 0, 1)
    with pytest.raises(ValueError, match="index has 3 rows"):
        structured_derivatives(point, np.array([[0, 1], [2, 3], [4, 5]]), outer, 6, 0, 1)
