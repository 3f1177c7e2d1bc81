"""In situ pipeline: manifests, fitted protocols, RMSE table, cycles (Fig. 3 physics)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from histmuscle.experiments import insitu
from histmuscle.io.traces import read_manifest
from histmuscle.muscles import get
from histmuscle.simulate.ergometer import LengthProtocol, Stimulation, fit_ramp_protocol

HEADER = "trial,file,time_col,length_col,force_col,stim_on_s,stim_off_s,role\n"


def _write_traces(tmp_path, plugin: str, seed: int = 0):
    """Traces made by simulating ``plugin`` on the default muscle, plus measurement noise."""
    rng = np.random.default_rng(seed)
    muscle = insitu.InSituMuscle.from_json()
    stim = Stimulation(0.5, 4.0)
    t = np.round(np.arange(0.0, 4.5, 0.01), 6)
    cols = {"Time (s)": t}
    protocols = {
        "ref": LengthProtocol(np.array([0.0]), np.array([9e-3])),
        "s6": LengthProtocol(np.array([1.5, 2.167]), np.array([3e-3, 9e-3])),
    }
    for name, protocol in protocols.items():
        r = insitu.simulate_trial(plugin, muscle, protocol, stim, 4.5)
        cols[f"F{name} (N)"] = np.interp(t, r.time_s, r.force_N) + rng.normal(0, 0.05, t.size)
        cols[f"L{name} (mm)"] = protocol.length(t) * 1e3 + rng.normal(0, 0.03, t.size)
    with open(tmp_path / "traces.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows(zip(*cols.values()))
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(
        HEADER
        + "ref,traces.csv,Time (s),Lref (mm),Fref (N),0.5,4.0,reference\n"
        + "s6,traces.csv,Time (s),Ls6 (mm),Fs6 (N),0.5,4.0,test\n"
    )
    return manifest


def test_manifest_recovers_the_generating_plugin(tmp_path):
    manifest = _write_traces(tmp_path, "hill_fd_fe")
    results = insitu.run_manifest(manifest, tmp_path, ("hill", "hill_fd_fe"))
    err = {r.plugin: r.rmse("from_stretch") for r in results}
    # the generating model reproduces its own traces (noise 0.05 N, fitted ramp), Hill does not
    assert err["hill_fd_fe"] < 0.15
    assert err["hill"] > 5 * err["hill_fd_fe"]
    rows = insitu.write_rmse_table(results, tmp_path / "rmse.csv")
    assert {(r["plugin"], r["window"]) for r in rows} == {
        (p, w) for p in ("hill", "hill_fd_fe") for w in ("stimulated", "from_stretch")
    }
    with open(tmp_path / "rmse.csv") as fh:
        assert next(csv.reader(fh)) == ["plugin", "trial", "window", "rmse_N"]


def test_scale_to_reference_matches_the_reference_force(tmp_path):
    manifest = _write_traces(tmp_path, "hill")
    muscle = insitu.InSituMuscle.from_json()
    # the traces were made with the default Fmax: start from a wrong one and recover it
    wrong = muscle.with_fmax(float(muscle.params.fmax_N[0]) * 1.3)
    results = insitu.run_manifest(
        manifest, tmp_path, ("hill",), scale_to_reference=True, muscle=wrong
    )
    assert results[0].fmax_N == pytest.approx(float(muscle.params.fmax_N[0]), rel=5e-3)


def test_fit_ramp_protocol_recovers_corners():
    t = np.arange(0, 6, 0.01)
    truth = LengthProtocol(np.array([2.0, 3.0]), np.array([0.0, 6e-3]))
    noisy = truth.length(t) + np.random.default_rng(1).normal(0, 5e-5, t.size)
    fit = fit_ramp_protocol(t, noisy)
    np.testing.assert_allclose(fit.corner_times_s, [2.0, 3.0], atol=0.02)
    np.testing.assert_allclose(fit.corner_lengths_m, [0.0, 6e-3], atol=2e-5)


@pytest.mark.parametrize(
    "line, message",
    [
        ("a,f.csv,t,l,f,1,2,control\n", "role 'control'"),
        ("a,f.csv,t,l,f,3,2,test\n", "stim_on_s < stim_off_s"),
        ("a,f.csv,t,l,f,x,2,test\n", "must be numbers"),
    ],
)
def test_manifest_errors_name_the_row(tmp_path, line, message):
    path = tmp_path / "m.csv"
    path.write_text(HEADER + line)
    with pytest.raises(ValueError, match=message):
        read_manifest(path)


def test_missing_trace_file_says_where_to_get_it(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text(HEADER + "a,nothere.csv,t,l,f,1,2,test\n")
    with pytest.raises(FileNotFoundError, match="nothere.csv"):
        insitu.run_manifest(path, tmp_path, ("hill",))


def test_unknown_plugin_fails_before_simulating(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text(HEADER + "a,nothere.csv,t,l,f,1,2,test\n")
    with pytest.raises(ValueError, match="available: .*hill_fd_fe"):
        insitu.run_manifest(path, tmp_path, ("hil",))


@pytest.fixture(scope="module")
def cycles():
    rows, _ = insitu.run_cycles(("hill", "hill_fd_fe"))
    return {(r["plugin"], r["cycle"], r["preceding_mm"]): r["final_force_N"] for r in rows}


def test_shorten_stretch_depression_is_cumulative(cycles):
    f = [cycles[("hill_fd_fe", "shorten_stretch", pre)] for pre in (0, 2, 4)]
    assert f[0] > f[1] > f[2]
    # Hill alone has no memory: the same final force whatever came before
    hill = [
        cycles[("hill", c, pre)]
        for c in ("shorten_stretch", "stretch_shorten")
        for pre in (0, 2, 4)
    ]
    assert np.ptp(hill) < 1e-3 * np.mean(hill)


def test_stretch_shorten_does_not_depend_on_preceding_stretch(cycles):
    f = np.array([cycles[("hill_fd_fe", "stretch_shorten", pre)] for pre in (0, 2, 4)])
    assert np.ptp(f) < 0.02 * f.mean()


def test_protocols_compare_with_published_values():
    rows = insitu.run_protocols(("hill_fd_fe",))
    fe = [r for r in rows if r["quantity"] == "fe_N"]
    assert len(fe) == 9
    sim = np.array([r["simulated_N"] for r in fe])
    pub = np.array([r["published_N"] for r in fe])
    # FE grows with stretch magnitude at every speed, as measured, within 0.6 N of it
    assert np.all(np.diff(sim.reshape(3, 3), axis=1) > 0)
    assert np.max(np.abs(sim - pub)) < 0.6


def test_limb_hysteresis_at_its_lower_bound_finishes() -> None:
    """The limb switch's hysteresis bounds the FE force's sliding mode at L = l_opt: the limb
    changes grow as 1 / hysteresis (at 0 they never end, hence the option's lower bound); at
    the bound the stretch-shorten cycle that crosses L = l_opt still finishes, with more limb
    events than at the default and the same force to 1 %."""
    muscle = insitu.InSituMuscle.from_json()
    protocol, stim = insitu.cycle_protocol("stretch_shorten", 4), Stimulation(0.5, 4.0)
    low = get("hill_fd_fe").option_ranges["fe_limb_hysteresis"][0]
    default = insitu.simulate_trial("hill_fd_fe", muscle, protocol, stim, 4.5)
    tight = insitu.simulate_trial("hill_fd_fe", muscle, protocol, stim, 4.5, fe_limb_hysteresis=low)
    assert tight.n_events > 10 * default.n_events, (tight.n_events, default.n_events)
    peak = default.force_N.max()
    assert abs(tight.force_N.max() - peak) < 0.01 * peak


def test_a_stretch_far_beyond_the_force_length_domain_is_refused_before_the_run():
    """A 1 m stretch of the 36 mm cat soleus returned 1.9e152 N; a 60 mm one stalled the
    integration. Both are refused (the fibre would exceed 2.5 l_opt beside a slack tendon)."""
    muscle = insitu.InSituMuscle.from_json()
    stim = Stimulation(0.5, 2.0)
    for stretch_m in (1.0, 0.06):
        ramp = LengthProtocol(np.array([1.0, 1.5]), np.array([0.0, stretch_m]))
        with pytest.raises(ValueError, match="far beyond the force-length curves' domain"):
            insitu.simulate_trial("hill", muscle, ramp, stim, 2.0)


def test_a_fibre_past_the_curves_domain_is_warned_about():
    """A 54 mm stretch puts the fibre at ~1.9 l_opt (past OpenSim's 1.8): the result comes with
    a warning naming the muscle and the length."""
    muscle = insitu.InSituMuscle.from_json()
    ramp = LengthProtocol(np.array([1.0, 1.5]), np.array([0.0, 0.054]))
    with pytest.warns(UserWarning, match=r"cat_soleus: the fibre reaches 1\.9\d l_opt"):
        r = insitu.simulate_trial("hill", muscle, ramp, Stimulation(0.5, 2.0), 2.0)
    assert np.all(np.isfinite(r.force_N))
