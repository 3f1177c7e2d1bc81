"""The sundials engine: integrate_hybrid's CVODES stepping (kept warm across events) on systems
with known solutions, and the engine on a falling optimiser candidate against a tight run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import sparse

from histmuscle.model.excitations import ExcitationPattern
from histmuscle.model.posture import standing_posture
from histmuscle.optimize.jump import BOUNDS, COLLAPSE_DROP_M, decode, encode
from histmuscle.simulate.hybrid import HybridSystem, integrate_hybrid
from histmuscle.simulate.jumper import DATA_DIR, Jumper, simulate

T_CROSS = np.log(2.0)  # y = exp(-t) reaches 0.5
ONE_BY_ONE = sparse.csc_matrix(np.ones((1, 1)))


def _cvodes(rows, update, rhs, jac, y0, d0, t_eval, events=(), method="CVODES", **options):
    """integrate_hybrid (CVODES) on the system of event rows ``rows``: the switching functions
    and then a row per watched event of ``events``; the Jacobian's one nonzero ``jac``."""

    def switching(tt, y, d):
        return rows(tt, y, d)[: rows(tt, y, d).size - len(events)]

    system = HybridSystem(rhs, switching, update, jac, event_rows=rows, jac_sparsity=ONE_BY_ONE)
    return integrate_hybrid(system, y0, d0, t_eval, method=method, events=events, **options)


def _switched_decay(dc: float, rtol: float = 1e-6, atol: float = 1e-9, method: str = "CVODES"):
    """y' = -y + c, c = 0 until y falls to 0.5 (at ln 2), then c = ``dc`` (latched): the
    right-hand side jumps by ``dc`` at the event. Returns (solution, t, exact y)."""
    t = np.linspace(0.0, 2.0, 201)
    sol = _cvodes(
        rows=lambda tt, y, d: np.array([y[0] - 0.5]),
        update=lambda tt, y, d: (y, {"on": np.array([1.0 if (y[0] < 0.5 or d["on"][0]) else 0.0])}),
        rhs=lambda tt, y, d: np.array([-y[0] + dc * d["on"][0]]),
        jac=lambda tt, y, d: np.array([-1.0]),
        y0=np.array([1.0]),
        d0={"on": np.array([0.0])},
        t_eval=t,
        rtol=rtol,
        atol=atol,
        method=method,
    )
    after = t > T_CROSS
    exact = np.where(after, dc + (0.5 - dc) * np.exp(-(t - T_CROSS)), np.exp(-t))
    return sol, t, exact


@pytest.mark.parametrize("dc, restarts", [(1e-7, 1), (0.3, 2)])
def test_a_jump_the_error_test_absorbs_steps_on_and_a_large_one_restarts(dc, restarts):
    """A right-hand-side jump of 1e-7 (h df ~1e-3 in the error norm) is integrated through
    warm; one of 0.3 restarts CVODES. Both follow the exact piecewise exponential."""
    sol, t, exact = _switched_decay(dc)
    assert sol.n_events == 1
    assert abs(sol.event_times[0] - T_CROSS) < 1e-5  # y's own error over |y'| = 0.5
    assert sol.n_restarts == restarts
    err = np.abs(sol.y[:, 0] - exact)
    assert err.max() < 2e-5, f"largest error {err.max():.2e}"


def test_one_system_integrates_alike_on_scipy_and_on_cvodes():
    """The switched decay as one HybridSystem (its Jacobian as the nonzeros of a sparse
    pattern) on scipy's BDF and on CVODES: one event at ln 2 and the exact solution on both."""
    for method in ("BDF", "CVODES"):
        sol, t, exact = _switched_decay(0.3, method=method)
        assert sol.n_events == 1 and abs(sol.event_times[0] - T_CROSS) < 1e-5, method
        assert np.abs(sol.y[:, 0] - exact).max() < 2e-5, method


def _decay(roots, events=()):
    """y' = -y from y = 1 on [0, 2] with no discrete state, event rows ``roots``."""
    return _cvodes(
        rows=roots,
        update=lambda tt, y, d: (y, d),
        rhs=lambda tt, y, d: -y,
        jac=lambda tt, y, d: np.array([-1.0]),
        y0=np.array([1.0]),
        d0={},
        t_eval=np.linspace(0.0, 2.0, 201),
        rtol=1e-8,
        atol=1e-10,
        events=events,
    )


class _Falling:
    """A watched event: the row's falling crossings, stopping at the first."""

    direction, terminal = -1, True


def test_a_terminal_watched_event_stops_at_its_root_and_no_rows_run_to_the_end():
    """Watched rows only in their direction (y - 0.7 rising never fires, y - 0.5 falling
    stops the run at ln 2 with the state there as the last row); without any row the run goes
    to the end. Both on the exact exponential."""
    sol = _decay(
        lambda tt, y, p: np.array([y[0] - 0.5, 0.7 - y[0]]), events=[_Falling(), _Falling()]
    )
    err = np.max(np.abs(sol.y[:, 0] - np.exp(-sol.t)))
    assert err < 1e-6
    # the numerical solution's root: off ln 2 by at most its own error over |y'| = 0.5
    assert abs(sol.t_terminal - T_CROSS) <= 2.0 * err + 1e-12
    assert abs(sol.y[-1, 0] - 0.5) < 1e-10
    assert sol.t_events[0] == [sol.t_terminal] and sol.t_events[1] == []
    assert sol.t[-1] == sol.t_terminal and sol.t[-2] < T_CROSS
    free = _decay(lambda tt, y, p: np.zeros(0))
    assert free.t[-1] == 2.0 and free.t_terminal is None
    assert np.max(np.abs(free.y[:, 0] - np.exp(-free.t))) < 1e-6


def test_a_row_that_stays_exactly_zero_after_its_root_restarts_instead_of_failing(capsys):
    """y' = -1 from 1 with the row max(y - 0.5, 0): it reaches zero and stays there, so right
    after that root CVODES finds it zero again a rounding step later ("root found at and very
    near t", CV_ILL_INPUT; seen once in the quick study's optimiser). The engine restarts
    there and goes on: the exact line to the end, one root (a null event), one restart, and
    SUNDIALS's message of the handled error is not printed."""
    sol = _cvodes(
        rows=lambda tt, y, d: np.array([max(y[0] - 0.5, 0.0)]),
        update=lambda tt, y, d: (y, d),
        rhs=lambda tt, y, d: np.array([-1.0]),
        jac=lambda tt, y, d: np.array([0.0]),
        y0=np.array([1.0]),
        d0={},
        t_eval=np.linspace(0.0, 1.0, 11),
        rtol=1e-8,
        atol=1e-10,
    )
    assert sol.t[-1] == 1.0
    np.testing.assert_allclose(sol.y[:, 0], 1.0 - sol.t, atol=1e-12)
    assert sol.n_null_events == 1 and sol.n_restarts == 2
    assert "very near" not in capsys.readouterr().out


def test_threads_integrate_alike_and_leave_stdout_alone():
    """The same run in four threads at once (as in a dask worker's task threads): the same
    solutions, and ``sys.stdout`` is what it was (the message redirection is main-thread
    only; overlapping swaps of it could leave it swapped)."""
    import sys
    from concurrent.futures import ThreadPoolExecutor

    def one(_):
        return _cvodes(
            rows=lambda tt, y, d: np.array([max(y[0] - 0.5, 0.0)]),
            update=lambda tt, y, d: (y, d),
            rhs=lambda tt, y, d: np.array([-1.0]),
            jac=lambda tt, y, d: np.array([0.0]),
            y0=np.array([1.0]),
            d0={},
            t_eval=np.linspace(0.0, 1.0, 11),
            rtol=1e-8,
            atol=1e-10,
        )

    before = sys.stdout
    with ThreadPoolExecutor(4) as pool:
        sols = list(pool.map(one, range(4)))
    assert sys.stdout is before
    for sol in sols:
        np.testing.assert_allclose(sol.y[:, 0], 1.0 - sol.t, atol=1e-12)


def test_an_update_that_reads_the_state_sees_the_crossed_side():
    """y' = -1 from 1, a row that reaches exactly zero at y = 0.5 (y rounded to 1e-12, as a
    state resolves only a few ulps across CVODES's final root bracket) and an update that
    latches when y < 0.5 strictly, then drives y' = -2. Applied at CVODES's root, where the
    row is exactly zero, the update saw nothing to do and the event was lost (the default
    hill_fd_fe jump with updates at the root was 15 mm off); applied just past it, it
    happens."""
    t = np.linspace(0.0, 1.0, 101)
    sol = _cvodes(
        rows=lambda tt, y, d: np.array([round(y[0], 12) - 0.5]),
        update=lambda tt, y, d: (y, {"on": np.array([1.0 if (y[0] < 0.5 or d["on"][0]) else 0.0])}),
        rhs=lambda tt, y, d: np.array([-1.0 - d["on"][0]]),
        jac=lambda tt, y, d: np.array([0.0]),
        y0=np.array([1.0]),
        d0={"on": np.array([0.0])},
        t_eval=t,
        rtol=1e-8,
        atol=1e-10,
    )
    assert sol.n_events == 1 and abs(sol.event_times[0] - 0.5) < 1e-9
    exact = np.where(t <= 0.5, 1.0 - t, 0.5 - 2.0 * (t - 0.5))
    np.testing.assert_allclose(sol.y[:, 0], exact, atol=1e-8)


def test_a_falling_optimiser_candidate_is_within_a_millimetre_of_a_tight_run():
    """A CMA-ES-like candidate around the embedded control jump (seed 4; it stumbles, with
    fibres at vmax and at their length bound) on sundials at its default tolerance against
    sundials at rtol 1e-7: within 1 mm of COM (at rtol 1e-4 it was 23 mm off)."""
    control = DATA_DIR / "cmj_max_height"
    x0 = encode(
        json.loads((control / "best_posture.json").read_text()),
        ExcitationPattern.from_json(control / "best_excitations.json"),
    )
    lo, hi = BOUNDS
    x = np.clip(x0 + 0.1 * (hi - lo) * np.random.default_rng(4).normal(size=x0.size), lo, hi)
    posture_kw, pattern = decode(x)
    posture = standing_posture(**posture_kw)
    j = Jumper("hill", pattern)
    y0, d0 = j.initial_state(posture.q)
    kw = {
        "standing_com_y_m": posture.com_y_m,
        "collapse_below_m": posture.com_y_m - COLLAPSE_DROP_M,
    }
    ref = simulate(j, y0, d0, 1.2, engine="sundials", rtol=1e-7, **kw)
    got = simulate(j, y0, d0, 1.2, engine="sundials", **kw)
    n = min(len(ref.time_s), len(got.time_s))
    dev = np.max(np.linalg.norm(got.com_m[:n] - ref.com_m[:n], axis=1))
    assert dev < 1e-3, f"COM {dev * 1e3:.2f} mm off"
    assert (got.fibre_length_m / j.model.params.l_opt_m).min() > 0.19  # no fibre through its bound
