"""Results of a whole-body simulation: the :class:`Trajectory`, its CSV files, summary, plots."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from histmuscle.io import run_dir
from histmuscle.io.force_plate import flight_height_m

if TYPE_CHECKING:  # pragma: no cover
    from histmuscle.simulate.compiled import CompiledJumper
    from histmuscle.simulate.hybrid import HybridSolution
    from histmuscle.simulate.reference import Jumper

G = 9.81  # m/s^2, as the body's gravity


def _numpy_outputs(
    jumper: Jumper, sides: list[np.ndarray], t: float, y: np.ndarray, d: dict
) -> dict[str, Any]:
    """What :meth:`Trajectory.from_solution` records at ``(t, y)`` (keyed by its fields, as
    :meth:`CompiledJumper.outputs_at`), from :meth:`Jumper.evaluate` and Pinocchio."""
    import pinocchio as pin

    from histmuscle.model.contact import ground_reaction

    r = jumper.evaluate(t, y, d, full=True)
    jm = jumper.model
    out, ctx = r["outputs"], r["ctx"]
    feet, cops = np.zeros((2, 3)), np.zeros((2, 3))
    grf = np.zeros(2)
    if r["contact"] is not None:
        cs = r["contact"]
        grf = cs.forces[:, :2].sum(axis=0)
        for k, sel in enumerate(sides):
            gr = ground_reaction(jm.contact, cs.forces, cs.positions, select=sel)
            feet[k] = gr.force
            cops[k] = np.nan_to_num(gr.cop) if gr.force[1] > 0 else 0.0
    com = pin.centerOfMass(jm.pin_model, jumper.data, r["q"], r["v"], r["a"])
    return {
        "force_N": out.tendon_force_N,
        "fe_N": out.fe_N,
        "fd_N": out.fd_N,
        "activation": ctx.activation,
        "excitation": r["excitation"],
        "fibre_length_m": ctx.fibre_length * jm.params.l_opt_m,
        "grf_N": grf,
        "grf_feet_N": feet,
        "cop_feet_m": cops,
        "com_m": np.asarray(com)[:2],
        "com_velocity_m_per_s": np.asarray(jumper.data.vcom[0])[:2],
        "com_acceleration_m_per_s2": np.asarray(jumper.data.acom[0])[:2],
    }


@dataclass
class Trajectory:
    """Time series of one jumper run (SI units; forces N; lengths m; angles rad).

    Arrays are (n_t, ...) at the output times ``time_s``. ``grf_N`` is the ground reaction
    summed over both feet, (n_t, 2) as (fx, fy), y up. ``com_m``/``com_velocity_m_per_s`` are
    (n_t, 2) (x, y). Muscle arrays are (n_t, n_mtu) in ``mtu_names`` order.
    """

    muscle_model: str
    time_s: np.ndarray
    coordinate_names: tuple[str, ...]
    q: np.ndarray
    v: np.ndarray
    mtu_names: tuple[str, ...]
    force_N: np.ndarray
    fe_N: np.ndarray
    fd_N: np.ndarray
    activation: np.ndarray
    excitation: np.ndarray
    fibre_length_m: np.ndarray
    grf_N: np.ndarray
    com_m: np.ndarray
    com_velocity_m_per_s: np.ndarray
    com_acceleration_m_per_s2: np.ndarray
    body_mass_kg: float
    standing_com_y_m: float
    takeoff_time_s: float | None = None
    apex_time_s: float | None = None
    wall_time_s: float = float("nan")
    total_wall_time_s: float = float("nan")
    n_rhs: int = 0
    n_jac: int = 0
    n_steps: int = 0
    n_discrete_events: int = 0
    n_null_events: int = 0
    n_restarts: int = 0  # solver (re)starts (integrate_hybrid's HybridSolution.n_restarts)
    engine: str | None = None  # "sundials" or "pinocchio" (histmuscle.simulate.jumper.simulate)
    # Per foot (right, left): force (n_t, 2, 3), N, and centre of pressure (n_t, 2, 3), m
    # (0 where the foot carries no load, as OpenSim's external-loads files expect).
    grf_feet_N: np.ndarray | None = None
    cop_feet_m: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def from_solution(
        cls,
        jumper: Jumper,
        sol: HybridSolution,
        standing_com_y_m: float | None = None,
        compiled: CompiledJumper | None = None,
    ) -> Trajectory:
        """Evaluate forces, GRF and COM at every output sample of ``sol``: with Pinocchio and
        numpy (:meth:`Jumper.evaluate`), or with ``compiled``'s graph
        (:meth:`CompiledJumper.outputs_at`, the same quantities, ~5x faster per sample)."""
        jm = jumper.model
        n_t, nq, nv = sol.t.size, jm.nq, jm.nv
        if compiled is None:
            sample = partial(
                _numpy_outputs, jumper, [jm.contact.indices(f"_{side}") for side in ("r", "l")]
            )
        else:
            last: list[Any] = [None, None]  # samples share a discrete state between events

            def sample(t: float, y: np.ndarray, d: dict) -> dict[str, np.ndarray]:
                if d is not last[0]:
                    last[:] = [d, compiled.parameters(d, jumper.pattern)]
                return compiled.outputs_at(t, y, last[1])

        arrs: dict[str, np.ndarray] = {}  # the Trajectory's fields, shaped by the first sample
        for i, (t, y, d) in enumerate(zip(sol.t, sol.y, sol.discrete, strict=True)):
            for k, val in sample(float(t), y, d).items():
                if i == 0:
                    arrs[k] = np.empty((n_t, *np.shape(val)))
                arrs[k][i] = val
        takeoff = sol.t_events[0][0] if sol.t_events and sol.t_events[0] else None
        apex = sol.t_events[1][0] if len(sol.t_events) > 1 and sol.t_events[1] else None
        return cls(
            muscle_model=jm.plugin.name,
            time_s=np.asarray(sol.t, dtype=float),
            coordinate_names=jm.body.coordinate_names,
            q=sol.y[:, :nq].copy(),
            v=sol.y[:, nq : nq + nv].copy(),
            mtu_names=jm.table.names,
            **arrs,
            body_mass_kg=jm.mass_kg,
            standing_com_y_m=float(
                arrs["com_m"][0, 1] if standing_com_y_m is None else standing_com_y_m
            ),
            takeoff_time_s=takeoff,
            apex_time_s=apex,
            n_discrete_events=sol.n_events,
        )

    # -- scalar outcomes -------------------------------------------------------------------------
    def com_apex_rise(self) -> tuple[float | None, str]:
        """(COM rise above standing at the apex, m; how it was obtained).

        ``apex``: simulated apex; ``ballistic``: airborne at the end, apex extrapolated from
        the last COM height and vertical velocity; ``none``: no take-off (None). It counts the
        push-off extension before take-off too (about 9 cm for this jumper); the jump height
        people report is :meth:`flight_height`.
        """
        if self.apex_time_s is not None:
            k = int(np.argmin(np.abs(self.time_s - self.apex_time_s)))
            return float(self.com_m[k, 1] - self.standing_com_y_m), "apex"
        if self.takeoff_time_s is not None:
            y, vy = self.com_m[-1, 1], self.com_velocity_m_per_s[-1, 1]
            return float(y + max(vy, 0.0) ** 2 / (2 * G) - self.standing_com_y_m), "ballistic"
        return None, "none"

    def takeoff_velocity(self) -> float | None:
        """Vertical COM velocity at take-off, m/s (None: no take-off)."""
        if self.takeoff_time_s is None:
            return None
        return float(np.interp(self.takeoff_time_s, self.time_s, self.com_velocity_m_per_s[:, 1]))

    def flight_height(self) -> float:
        """Jump height as a force plate measures it: the COM rise after take-off,
        v_takeoff^2 / 2g, m; 0 for a run that never leaves the ground."""
        return flight_height_m(self.takeoff_velocity())

    def status(self) -> str:
        """How the run ended: ``jumped`` (left the ground moving up), ``fell`` (the feet lost
        contact while the COM moved down: the run stops there, no jump), ``collapsed`` (the COM
        fell below the collapse height), ``no_takeoff`` (on the ground to the end)."""
        if "collapse_time_s" in self.extra:
            return "collapsed"
        v = self.takeoff_velocity()
        if v is None:
            return "no_takeoff"
        return "jumped" if v > 0.0 else "fell"

    def summary(self) -> dict[str, Any]:
        """Scalar outcomes (JSON-ready; NaN -> None)."""
        rise, how = self.com_apex_rise()
        weight = self.body_mass_kg * G
        k_to = None
        if self.takeoff_time_s is not None:
            k_to = int(np.argmin(np.abs(self.time_s - self.takeoff_time_s)))
        s = {
            "muscle_model": self.muscle_model,
            "status": self.status(),
            "jump_height_m": self.flight_height(),
            "jump_height_method": (
                "takeoff_velocity" if self.takeoff_time_s is not None else "no_takeoff"
            ),
            "com_apex_rise_m": rise,
            "com_apex_rise_method": how,
            "takeoff_time_s": self.takeoff_time_s,
            "apex_time_s": self.apex_time_s,
            "takeoff_com_velocity_m_per_s": self.takeoff_velocity(),
            "peak_vertical_grf_bw": float(np.max(self.grf_N[:, 1]) / weight),
            "min_vertical_grf_bw": float(
                np.min(self.grf_N[: (k_to or len(self.time_s)), 1]) / weight
            ),
            "com_lowering_m": float(
                self.standing_com_y_m - np.min(self.com_m[: (k_to or len(self.time_s)), 1])
            ),
            "body_mass_kg": self.body_mass_kg,
            "standing_com_y_m": self.standing_com_y_m,
            "end_time_s": float(self.time_s[-1]),
            "wall_time_s": self.wall_time_s,
            "total_wall_time_s": self.total_wall_time_s,
            "n_rhs": self.n_rhs,
            "n_jacobians": self.n_jac,
            "n_steps": self.n_steps,
            "n_discrete_events": self.n_discrete_events,
            "engine": self.engine,
            "peak_fe_N": float(np.max(self.fe_N)),
            "peak_fd_N": float(np.max(self.fd_N)),
        }
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in s.items()
        }

    # -- files -----------------------------------------------------------------------------------
    def grf_columns(self) -> dict[str, np.ndarray]:
        return {"time_s": self.time_s, "fx_N": self.grf_N[:, 0], "fy_N": self.grf_N[:, 1]}

    def kinematics_columns(self) -> dict[str, np.ndarray]:
        cols = {"time_s": self.time_s}
        for i, name in enumerate(self.coordinate_names):
            unit = "m" if name in ("trunk_tx", "trunk_ty") else "rad"
            cols[f"{name}_{unit}"] = self.q[:, i]
        cols["com_x_m"], cols["com_y_m"] = self.com_m[:, 0], self.com_m[:, 1]
        return cols

    def muscle_columns(self) -> dict[str, np.ndarray]:
        cols = {"time_s": self.time_s}
        fields = ("force_N", "fe_N", "fd_N", "activation", "excitation", "fibre_length_m")
        for i, name in enumerate(self.mtu_names):
            cols.update({f"{name}_{f}": getattr(self, f)[:, i] for f in fields})
        return cols

    def write(self, out_dir: str | Path, plots: bool = True) -> None:
        """Write summary.json, grf.csv, kinematics.csv, muscles.csv (+ PNG plots)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        run_dir.write_columns(out / run_dir.GRF, self.grf_columns())
        run_dir.write_columns(out / run_dir.KINEMATICS, self.kinematics_columns())
        run_dir.write_columns(out / run_dir.MUSCLES, self.muscle_columns())
        run_dir.write_summary(out, self.summary())
        self.write_opensim(out)
        if plots:
            self.plot(out)

    def write_opensim(self, out_dir: str | Path) -> list[Path]:
        """``kinematics.mot`` (angles in degrees, translations in m), ``grf.mot`` (OpenSim
        external-loads layout, one plate per foot: ``r_ground_force``, ``l_ground_force``)
        and ``muscles.sto`` (force, FE, FD in N, activation, fibre length in m per MTU)."""
        from histmuscle.io.opensim_files import write_grf_mot, write_mot, write_sto

        out = Path(out_dir)
        kin = {}
        for i, name in enumerate(self.coordinate_names):
            linear = name in ("trunk_tx", "trunk_ty")
            kin[name] = self.q[:, i] if linear else np.degrees(self.q[:, i])
        paths = [write_mot(out / "kinematics.mot", self.time_s, kin, True, "kinematics")]
        if self.grf_feet_N is not None and self.cop_feet_m is not None:
            paths.append(
                write_grf_mot(
                    out / "grf.mot",
                    self.time_s,
                    self.grf_feet_N.transpose(1, 0, 2),
                    self.cop_feet_m.transpose(1, 0, 2),
                    np.zeros((2, self.time_s.size, 3)),
                    ("r_ground_force", "l_ground_force"),
                    torque_prefix=("r_ground_torque", "l_ground_torque"),
                    name="grf",
                )
            )
        cols = {k: v for k, v in self.muscle_columns().items() if k != "time_s"}
        paths.append(write_sto(out / "muscles.sto", self.time_s, cols, name="muscles"))
        return paths

    def plot(self, out_dir: str | Path) -> list[Path]:
        """PNG plots: GRF, joint angles, COM height, a few muscles. Returns the paths."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        out = Path(out_dir)
        t = self.time_s
        files = []
        weight = self.body_mass_kg * G

        def save(fig: Any, name: str) -> None:
            for ax in fig.axes:
                if self.takeoff_time_s is not None:
                    ax.axvline(self.takeoff_time_s, color="0.6", ls="--", lw=0.8)
                ax.set_xlabel("time (s)")
            fig.tight_layout()
            fig.savefig(out / name, dpi=110)
            plt.close(fig)
            files.append(out / name)

        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(t, self.grf_N[:, 1] / weight, label="vertical")
        ax.plot(t, self.grf_N[:, 0] / weight, label="horizontal")
        ax.set_ylabel("GRF (BW)")
        ax.legend()
        ax.set_title(f"Ground reaction ({self.muscle_model})")
        save(fig, "grf.png")

        fig, ax = plt.subplots(figsize=(6, 3.5))
        for name in ("hip_r", "knee_r", "ankle_r", "midfoot_r", "toe_r"):
            if name in self.coordinate_names:
                ax.plot(t, np.degrees(self.q[:, self.coordinate_names.index(name)]), label=name)
        ax.set_ylabel("angle (deg)")
        ax.legend(fontsize=8)
        ax.set_title("Joint angles (right leg)")
        save(fig, "joint_angles.png")

        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(t, self.com_m[:, 1])
        ax.axhline(self.standing_com_y_m, color="0.6", lw=0.8)
        ax.set_ylabel("COM height (m)")
        ax.set_title("Centre of mass")
        save(fig, "com_height.png")

        picks = [
            n for n in ("glut_max_r", "vas_lat_r", "soleus_r", "med_gas_r") if n in self.mtu_names
        ]
        fig, axes = plt.subplots(len(picks), 1, figsize=(6, 2.0 * len(picks)), sharex=True)
        for ax, name in zip(np.atleast_1d(axes), picks, strict=True):
            i = self.mtu_names.index(name)
            ax.plot(t, self.force_N[:, i], label="force")
            ax.plot(t, self.fe_N[:, i], label="FE")
            ax.plot(t, self.fd_N[:, i], label="FD")
            ax.set_ylabel(f"{name} (N)", fontsize=8)
        np.atleast_1d(axes)[0].legend(fontsize=7)
        save(fig, "muscles.png")
        return files
