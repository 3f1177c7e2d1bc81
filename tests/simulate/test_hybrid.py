"""integrate_hybrid on hybrid systems with known (analytic) solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from histmuscle.simulate.hybrid import HybridSystem, integrate_hybrid

G, H0, E = 9.81, 1.0, 0.8  # gravity, drop height, coefficient of restitution


def _bouncing_ball() -> HybridSystem:
    """y = (height, velocity); at impact the velocity reverses, scaled by E."""

    def rhs(t, y, d):
        return np.array([y[1], -G])

    def switching(t, y, d):
        return np.array([y[0]])

    def update(t, y, d):
        if y[0] <= 0.0 and y[1] < 0.0:  # an impact (the bisection lands just below 0)
            return np.array([-y[0], -E * y[1]]), {"bounces": d["bounces"] + 1}
        return y, d

    return HybridSystem(rhs, switching, update)


def _ball_analytic(n_bounces: int) -> tuple[np.ndarray, np.ndarray]:
    """Impact times and the upward speeds right after them."""
    t1 = math.sqrt(2.0 * H0 / G)
    v_impact = G * t1
    times, speeds = [t1], [E * v_impact]
    for _ in range(n_bounces - 1):
        times.append(times[-1] + 2.0 * speeds[-1] / G)
        speeds.append(E * speeds[-1])
    return np.array(times), np.array(speeds)


def _ball_state(t: np.ndarray, times: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """Analytic (height, velocity) at times t before the last listed impact."""
    out = np.empty((t.size, 2))
    for i, ti in enumerate(t):
        k = np.searchsorted(times, ti, side="right")  # impacts so far
        if k == 0:
            out[i] = (H0 - 0.5 * G * ti**2, -G * ti)
        else:
            s = ti - times[k - 1]
            out[i] = (speeds[k - 1] * s - 0.5 * G * s**2, speeds[k - 1] - G * s)
    return out


@pytest.mark.parametrize("method", ["RK45", "LSODA", "Radau"])
def test_bouncing_ball_event_times(method: str) -> None:
    times, speeds = _ball_analytic(6)
    t_end = times[4] + 0.5 * (times[5] - times[4])  # between the 5th and 6th impacts
    t_eval = np.linspace(0.0, t_end, 301)
    sol = integrate_hybrid(
        _bouncing_ball(),
        np.array([H0, 0.0]),
        {"bounces": 0},
        t_eval,
        method=method,
        rtol=1e-10,
        atol=1e-12,
    )
    events = np.array(sol.event_times)
    assert events.size == 5, events
    np.testing.assert_allclose(events, times[:5], atol=1e-6)
    np.testing.assert_allclose(sol.y, _ball_state(t_eval, times, speeds), atol=1e-5)
    # The discrete state recorded with each output is the one in force at that time.
    bounces = np.array([d["bounces"] for d in sol.discrete])
    np.testing.assert_array_equal(bounces, np.searchsorted(times, t_eval, side="right"))
    assert sol.n_events == 5 and sol.n_rhs > 0 and sol.n_steps > 0


def _thermostat() -> HybridSystem:
    """dy/dt = d; d flips to -1 when y reaches 1 and to +1 when y reaches 0."""

    def rhs(t, y, d):
        return np.array([d["dir"]])

    def switching(t, y, d):
        return np.array([y[0] - 1.0, y[0]])

    def update(t, y, d):
        if y[0] >= 1.0:
            return y, {"dir": -1.0}
        if y[0] <= 0.0:
            return y, {"dir": 1.0}
        return y, d

    return HybridSystem(rhs, switching, update)


@pytest.mark.parametrize("method", ["RK45", "LSODA", "BDF"])
def test_switched_rhs_piecewise_linear(method: str) -> None:
    # From y = 0.5 upwards: a triangle wave of period 2 with peaks at t = 0.5 + 2k.
    t_eval = np.linspace(0.0, 6.3, 631)
    sol = integrate_hybrid(
        _thermostat(), np.array([0.5]), {"dir": 1.0}, t_eval, method=method, rtol=1e-9, atol=1e-12
    )
    phase = np.mod(t_eval + 0.5, 2.0)
    exact = np.where(phase < 1.0, phase, 2.0 - phase)
    np.testing.assert_allclose(sol.y[:, 0], exact, atol=1e-6)
    # Every analytic switch is found (events just after a switch, where y crosses back over
    # the threshold it touched, are allowed but must lie at the same time).
    switches = np.arange(0.5, 6.3, 1.0)
    events = np.array(sol.event_times)
    for ts in switches:
        assert np.min(np.abs(events - ts)) < 1e-6, (ts, events)
    assert np.all(np.min(np.abs(events[:, None] - switches[None, :]), axis=1) < 1e-6)
    dirs = np.array([d["dir"] for d in sol.discrete])
    inside = np.min(np.abs(t_eval[:, None] - switches[None, :]), axis=1) > 1e-3
    np.testing.assert_array_equal(dirs[inside], np.where(phase < 1.0, 1.0, -1.0)[inside])


@pytest.mark.parametrize(
    "method",
    ["LSODA", "RK45", "BDF", "Radau"],
)
def test_tstop_discontinuous_input(method: str) -> None:
    """dy/dt = u(t), u = 1 before t* and -2 from t* on (right-continuous): exact with t* a stop."""
    t_star = 1.0 / 3.0 + 0.5  # not a round number, not an output time

    def rhs(t, y, d):
        return np.array([1.0 if t < t_star else -2.0])

    system = HybridSystem(rhs, lambda t, y, d: None, lambda t, y, d: (y, d))
    t_eval = np.linspace(0.0, 2.0, 21)
    sol = integrate_hybrid(
        system,
        np.array([0.0]),
        {},
        t_eval,
        tstops=[t_star, 5.0],
        method=method,
        rtol=1e-6,
        atol=1e-9,
    )
    exact = np.where(t_eval < t_star, t_eval, t_star - 2.0 * (t_eval - t_star))
    np.testing.assert_allclose(sol.y[:, 0], exact, atol=1e-10)
    assert sol.n_events == 0 and sol.discrete == [{}] * t_eval.size


def test_tstops_are_not_crossed() -> None:
    """No rhs call of the segment before a stop time lies beyond it (the solver is restarted)."""
    t_star = 0.7
    late_calls: list[float] = []

    def rhs(t, y, d):
        if d["segment"] == 0 and t > t_star:
            late_calls.append(t)
        return np.array([1.0])

    def update(t, y, d):  # called at the start and at every stop time
        return y, {"segment": 0 if t < t_star else 1}

    system = HybridSystem(rhs, lambda t, y, d: None, update)
    sol = integrate_hybrid(
        system,
        np.array([0.0]),
        {"segment": 0},
        np.linspace(0, 2, 5),
        tstops=[t_star],
        method="RK45",
    )
    assert late_calls == []
    assert [d["segment"] for d in sol.discrete] == [0, 0, 1, 1, 1]
    np.testing.assert_allclose(sol.y[:, 0], np.linspace(0, 2, 5), atol=1e-12)


def test_bad_arguments() -> None:
    system = _bouncing_ball()
    y0, d0 = np.array([H0, 0.0]), {"bounces": 0}
    for t_eval in ([0.0, 1.0, 1.0], [0.0, 2.0, 1.0], [0.0], [[0.0, 1.0]]):
        with pytest.raises(ValueError, match="t_eval"):
            integrate_hybrid(system, y0, d0, np.array(t_eval))
    with pytest.raises(ValueError, match="Euler"):
        integrate_hybrid(system, y0, d0, np.array([0.0, 1.0]), method="Euler")


def test_chattering_is_reported() -> None:
    """A system that switches on every step trips max_events instead of hanging."""

    def update(t, y, d):
        return y, {"n": d["n"] + 1}

    system = HybridSystem(
        lambda t, y, d: np.array([1.0]), lambda t, y, d: np.array([math.sin(200.0 * t)]), update
    )
    with pytest.raises(RuntimeError, match="events"):
        integrate_hybrid(
            system, np.array([0.0]), {"n": 0}, np.array([0.0, 1.0]), method="RK45", max_events=10
        )


@pytest.mark.parametrize("method", ["BDF", "LSODA"])
def test_update_invisible_to_rhs_keeps_the_solver(method: str) -> None:
    """dy/dt = -y; crossings of y = 0.5 and 0.25 bump a counter the rhs ignores: with
    ``same_dynamics`` both are applied as events without a solver restart, the counter is in
    force from each crossing on, and y is exp(-t) as without events."""

    def rhs(t, y, d):
        return -y

    def switching(t, y, d):
        return np.array([y[0] - 0.5, y[0] - 0.25])

    def update(t, y, d):
        return y, {"count": int(np.sum(y[0] < np.array([0.5, 0.25])))}

    t_eval = np.linspace(0.0, 2.0, 41)
    t_cross = np.log([2.0, 4.0])
    for same in (None, lambda d1, d2: True):
        sol = integrate_hybrid(
            HybridSystem(rhs, switching, update, same_dynamics=same),
            np.array([1.0]),
            {"count": 0},
            t_eval,
            method=method,
            rtol=1e-9,
            atol=1e-12,
            skip_null_events=True,
        )
        np.testing.assert_allclose(sol.y[:, 0], np.exp(-t_eval), rtol=1e-6)
        np.testing.assert_allclose(sol.event_times, t_cross, atol=1e-6)
        expected = [int(np.sum(t >= t_cross - 1e-9)) for t in t_eval]
        assert [d["count"] for d in sol.discrete] == expected
        assert sol.n_events == 2 and sol.n_restarts == (3 if same is None else 1)


@pytest.mark.parametrize("gap", [1e-9, 1e-6])
def test_coalesce_joins_crossings_within_its_window(gap: float) -> None:
    """y = t; two switching functions cross at 0.5 and 0.5 + gap (wider than the crossing
    locator's 1e-10 s). With ``coalesce_s`` 1e-8 s a nanosecond apart is one event, within the
    window; a microsecond apart stays two events, each at its own time."""

    def switching(t, y, d):
        return np.array([y[0] - 0.5, y[0] - 0.5 - gap])

    def update(t, y, d):
        return y, {"count": int(np.sum(y[0] > 0.5 + np.array([0.0, gap])))}

    system = HybridSystem(lambda t, y, d: np.ones(1), switching, update)
    t_eval = np.linspace(0.0, 1.0, 11)
    for coalesce in (0.0, 1e-8):
        sol = integrate_hybrid(
            system,
            np.zeros(1),
            {"count": 0},
            t_eval,
            method="RK45",
            rtol=1e-10,
            atol=1e-12,
            coalesce_s=coalesce,
        )
        joined = coalesce > 0.0 and gap < coalesce
        assert sol.n_events == (1 if joined else 2)
        if joined:  # handled at the end of the window
            assert 0.5 + gap <= sol.event_times[0] <= 0.5 + coalesce + 2e-10
        else:
            np.testing.assert_allclose(sol.event_times, [0.5, 0.5 + gap], rtol=0, atol=2e-10)
        assert sol.discrete[-1]["count"] == 2
