"""The symmetric (one-leg) collocation model against the full two-leg model."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from histmuscle.collocation.guess import consistent_guess, guess_reference  # noqa: E402
from histmuscle.collocation.model import CollocationModel  # noqa: E402
from histmuscle.collocation.symmetric import SymmetricCollocationModel  # noqa: E402
from histmuscle.collocation.transcription import build_jump, mesh_of  # noqa: E402
from histmuscle.model.posture import standing_posture  # noqa: E402


def _models(plugin: str) -> tuple[CollocationModel, SymmetricCollocationModel]:
    """The two-leg model (exact paths: exactly left-right symmetric) and its reduction."""
    full = CollocationModel(plugin)
    return full, SymmetricCollocationModel(full)


@pytest.mark.parametrize("plugin", ["hill", "hill_fd_fe_smooth"])
def test_reduced_node_equations_are_the_full_models_rows(plugin) -> None:
    """On random symmetric states the full model's left-leg rows equal its right-leg rows (the
    body, contact, passive torques and muscles are mirror images), and the reduced model's
    residuals, muscle rates, fibre balances, forces, GRF and COM are the full model's rows."""
    full, sym = _models(plugin)
    rng = np.random.default_rng(3)
    red = sym.reduce_posture(standing_posture())
    f, r = full.implicit_node_function(), sym.implicit_node_function()
    E = sym._E
    for _ in range(5):
        q = red.q + rng.normal(0.0, 0.05, sym.nq)
        v, a = rng.normal(0.0, 1.0, sym.nq), rng.normal(0.0, 20.0, sym.nq)
        x = sym.layout.pack(
            {
                "activation": rng.uniform(0.01, 1.0, sym.n_mtu),
                "fibre_length": rng.uniform(0.7, 1.2, sym.n_mtu),
                **{k: rng.uniform(0.0, 0.1, sym.n_mtu) for k in sym.plugin.history_states},
            }
        )
        u, vm = rng.uniform(0.01, 1.0, sym.n_mtu), rng.uniform(-0.5, 0.5, sym.n_mtu)
        of = [
            np.array(z)
            for z in f(E @ q, E @ v, E @ a, sym.expand_x(x), sym.expand_mtu(u), sym.expand_mtu(vm))
        ]
        orr = [np.array(z) for z in r(q, v, a, x, u, vm)]
        res_f, res_r = of[0].ravel(), orr[0].ravel()
        scale = np.max(np.abs(res_f))
        assert np.max(np.abs(res_f[3:8] - res_f[8:13])) < 1e-12 * scale  # left == right
        assert np.max(np.abs(res_f[sym.coordinate_index] - res_r)) < 1e-12 * scale
        # muscle rates, fibre balances, forces: the kept MTUs' rows, mirrored to both legs
        assert np.allclose(sym.expand_x(orr[1].ravel()), of[1].ravel(), rtol=1e-12, atol=0)
        for k in (2, 3):
            assert np.allclose(
                sym.expand_mtu(orr[k].ravel()), of[k].ravel(), rtol=1e-12, atol=1e-12
            )
        assert np.allclose(orr[4], of[4], rtol=1e-12, atol=1e-9)  # GRF
        cf, cr = full.com_function()(E @ q, E @ v), sym.com_function()(q, v)
        assert all(
            np.allclose(np.array(a_), np.array(b_), atol=1e-14)
            for a_, b_ in zip(cf, cr, strict=True)
        )


def test_reduced_guess_expands_to_a_feasible_point_of_the_full_nlp() -> None:
    """The NLP's discretised dynamics integrated on the reduced model, expanded to both legs,
    satisfy the full model's NLP constraints and equal the full model's own integration."""
    full, sym = _models("hill")
    post = standing_posture()
    N = mesh_of(5, "radau2").n_points
    ug = np.tile(np.linspace(0.05, 0.6, N)[None, :], (13, 1))
    gs = consistent_guess(sym, ug, 0.2, post, scheme="radau2")
    gf = consistent_guess(full, ug, 0.2, post, scheme="radau2")
    E = sym._E
    expanded = {
        "T": gs["T"],
        "q": E @ gs["q"],
        "v": E @ gs["v"],
        "a": E @ gs["a"],
        "x": sym.expand_x(gs["x"]),
        "u": gs["u"],
        "vm": sym.expand_mtu(gs["vm"]),
    }
    for k in ("q", "v", "x", "vm"):
        assert np.allclose(expanded[k], gf[k], atol=1e-7), k
    nlp = build_jump(full, n_nodes=5, guess=expanded, T_bounds=(0.1, 1.0), scheme="radau2")
    g = ca.Function("g", [nlp.problem["x"]], [nlp.problem["g"]])
    gv = np.array(g(nlp.w0)).ravel()[: nlp.info["n_dynamics_constraints"]]
    assert np.max(np.abs(gv)) < 1e-6
    # and the reduced NLP is the smaller one, its guess as feasible
    nlp_s = build_jump(sym, n_nodes=5, guess=gs, T_bounds=(0.1, 1.0), scheme="radau2")
    gs_v = np.array(ca.Function("g", [nlp_s.problem["x"]], [nlp_s.problem["g"]])(nlp_s.w0))
    assert np.max(np.abs(gs_v.ravel()[: nlp_s.info["n_dynamics_constraints"]])) < 1e-6
    assert nlp_s.problem["x"].numel() < 0.6 * nlp.problem["x"].numel()
    # the same objective at the same motion: every term (height, effort over all 50 MTUs,
    # accelerations and tracked angles of both legs, GRF) counted as in the two-leg NLP
    expanded["grf"] = gs["grf"]
    for kw in ({}, {"track": True}):
        nlps = []
        for cm, g_ in ((full, expanded), (sym, gs)):
            track = guess_reference(g_) if kw else None
            nlps.append(
                build_jump(
                    cm,
                    n_nodes=5,
                    guess=g_,
                    T_bounds=(0.1, 1.0),
                    scheme="radau2",
                    track=track,
                    predictive=True,
                )
            )
        f = [
            float(
                ca.Function("f", [n.problem["x"], n.problem["p"]], [n.problem["f"]])(
                    n.w0, [0.7] if kw else []
                )
            )
            for n in nlps
        ]
        assert f[1] == pytest.approx(f[0], rel=1e-9, abs=1e-12), kw


def test_asymmetric_inputs_are_refused_by_name() -> None:
    full, sym = _models("hill")
    post = standing_posture()
    q = post.q.copy()
    knee_l = full.body.coordinate_names.index("knee_l")
    q[knee_l] += 0.01
    with pytest.raises(ValueError, match="posture q is not left-right symmetric"):
        sym.reduce_posture(dataclasses.replace(post, q=q))
    # within the tolerance: the mean of the two legs
    q[knee_l] = post.q[knee_l] + 2e-4
    red = sym.reduce_posture(dataclasses.replace(post, q=q)).q
    assert red[sym.coordinate_names.index("knee_r")] == pytest.approx(post.q[knee_l] + 1e-4)
    assert sym.reduce_posture(sym.reduce_posture(post)).q.shape == (sym.nq,)
    with pytest.raises(ValueError, match="already reduced"):
        SymmetricCollocationModel(sym)
    act = post.activation.copy()
    act[-1] += 0.1
    with pytest.raises(ValueError, match="activation is not left-right symmetric"):
        sym.reduce_posture(dataclasses.replace(post, activation=act))


def test_symmetric_collocation_writes_both_legs_and_warm_starts_from_them(tmp_path) -> None:
    """The pipeline on the reduced model (a few iterations: the plumbing): the outputs carry
    every coordinate and MTU, the left leg's equal the right's, and the saved solution (full
    layout) warm-starts a reduced run again."""
    from histmuscle.collocation.run import CollocationOptions, collocate_to_dir
    from histmuscle.io.run_dir import read_columns as read_csv

    _, sym = _models("hill")
    out = tmp_path / "a"
    s = collocate_to_dir(
        "hill",
        6,
        out,
        CollocationOptions(max_iter=3, replay_solution=False, scheme="first_order"),
        cm=sym,
    )
    assert s["symmetric"] is True
    kin, mus = read_csv(out / "kinematics.csv"), read_csv(out / "muscles.csv")
    assert np.array_equal(kin["knee_l_rad"], kin["knee_r_rad"]) and "toe_l_rad" in kin
    assert np.array_equal(mus["soleus_l_force_N"], mus["soleus_r_force_N"])
    with np.load(out / "solution.npz") as z:
        assert z["q"].shape[0] == 13 and z["x"].shape[0] == 100
    s2 = collocate_to_dir(
        "hill",
        6,
        tmp_path / "b",
        CollocationOptions(
            max_iter=2, replay_solution=False, scheme="first_order", warm_start_dir=out
        ),
        cm=sym,
    )
    assert s2["warm_start"].startswith(f"solution in {out}")
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["symmetric"] is True
