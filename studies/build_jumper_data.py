"""Derive the planar 13-DOF jumper (URDF + anthropometry + muscle tables) from gait2392.

Usage::

    python studies/build_jumper_data.py ../shared/opensim-models/gait2392_thelen2003muscle.osim \
        --strength-from ../shared/opensim-models/DynamicJumperModel.osim [--out-root .]

Writes ``urdf/jumper.urdf``, ``data/jumper_anthropometry.csv``, ``data/jumper_muscles.csv``,
``data/jumper_muscle_paths.csv`` and ``data/jumper_moving_points.csv`` under ``--out-root``
(default: the repository root). The committed files are this script's output.

Sources: gait2392 (Delp et al. 1990, IEEE Trans Biomed Eng 37:757; anthropometry Anderson &
Pandy 1999, Comput Methods Biomech Biomed Eng 2:201; Thelen 2003 muscle parameters as
distributed with OpenSim). Subject of McGowan, Neptune & Herzog (2013): female, 1.62 m,
71.2 kg. gait2392 represents a subject about 1.80 m tall, 75.16 kg (OpenSim documentation;
the mass is the sum of the file's body masses).

Modelling decisions (also written into the CSV headers):

* Scaling: lengths x (1.62 / 1.80); masses x (71.2 / m_gait2392); inertias x mass ratio x
  length ratio^2; optimal fibre and tendon slack lengths x length ratio; Fmax x mass
  ratio^(2/3) (geometric similarity: force ~ area ~ mass^(2/3)); pennation and
  vmax = 10 l_opt/s unchanged.
* Planar kinematics, 3-D geometry: every joint rotates about +z (oblique ankle and MTP axes
  become +z; subtalar and lumbar joints locked at 0), so the mediolateral (z) coordinate of
  every point is constant. We keep gait2392's z of joint centres, mass centres and path
  points (legs at z = +-0.0835 m x scale): motion and dynamics are planar (z never enters the
  planar equations), while MTU lengths keep the 3-D distances that gait2392's tendon slack
  and optimal fibre lengths were tuned to (dropping z shortens e.g. gluteus maximus by ~25 %,
  leaving it slack). ``--drop-z`` writes the pure sagittal projection instead.
* trunk = pelvis + torso (head-arms-trunk), frame = gait2392 pelvis frame.
* Knee: gait2392 moves the tibia on splines of the knee angle. We use a revolute knee at the
  least-squares fixed centre of that motion over the range -120 deg..0 deg (the point fixed in
  the tibia whose femur-frame position varies least); shank frame origin = that centre.
* Patella: massless and not a segment; its effect is carried by the quadriceps insertion
  points, which follow gait2392's MovingPathPoint splines of the knee angle in the shank frame
  (moment arms include d(point)/d(knee angle)).
* Foot: hindfoot = talus + rear of calcn (frame origin at the ankle centre); midfoot = front of
  calcn, from a mid-tarsal (Chopart) joint at 40 % of the heel-MTP distance, 2 cm above the
  calcn origin (unscaled); toes = gait2392 toes. calcn mass split 40/60 in proportion to the
  lengths, COMs at the centres of the two parts, shifted together to keep gait2392's COM,
  inertia residual (after the parallel-axis terms) split in proportion to m L^2.
* Paths: no wrapping surfaces in gait2392 (its wrap sets are empty). Conditional via points
  that are active in upright standing (all coordinates 0) are kept always active (hamstring
  and gastrocnemius condyle points, iliopsoas pelvic-brim point); the others (deep-flexion
  quadriceps points on the femoral condyles) are dropped, so lengths stay smooth in q.
* Muscles: 25 MTUs per leg as listed in ``ACTUATORS``; multi-part muscles are lumped as the
  path and fibre/tendon lengths of a representative part with the summed Fmax.
* Jumping strength (``--strength-from``, used for the committed files): gait2392's Delp et al.
  (1990) forces and fibre lengths come from cadaver data and make a weak jumper (our optimised
  countermovement jump reached 0.19 m, below the 0.25-0.5 m human range, with shooting and
  collocation agreeing). Anderson & Pandy's (1999) jumping model, distributed with OpenSim as
  ``DynamicJumperModel.osim``, has the same skeleton and paths but stronger, longer-fibred
  vasti, gastrocnemii and soleus. For each of our MTUs listed in ``JUMPING_SOURCES`` we take
  Fmax x (that model's Fmax of its lumped actuator / gait2392's summed Fmax of the muscles it
  lumps) and l_opt x (its l_opt / gait2392's l_opt of the same actuator), with the tendon slack
  length shortened so that l_opt + tendon slack is unchanged (the jumping model keeps these sums
  to 1 mm, which the script checks). Other MTUs keep gait2392's values.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from histmuscle.io.osim import (  # noqa: E402
    OsimBody,
    OsimConditionalPoint,
    OsimModel,
    OsimMovingPoint,
    OsimMuscleTable,
    read_osim_model,
    read_osim_muscles,
)
from histmuscle.model.paths import fmm_spline  # noqa: E402

SOURCE_HEIGHT_M = 1.80
SUBJECT_HEIGHT_M = 1.62
SUBJECT_MASS_KG = 71.2
MIDFOOT_FRACTION = 0.40
MIDFOOT_Y_CALCN_M = 0.02
MIDFOOT_RANGE_RAD = (-0.35, 0.35)  # ~ +-20 deg, midtarsal sagittal range (assumed)
KNEE_FIT_RANGE_RAD = (-2.0944, 0.0)
CITE = "gait2392_thelen2003muscle.osim (Delp et al. 1990; Anderson & Pandy 1999)"

# (jumper name, group, representative gait2392 muscle, [(other part, share of its Fmax)])
ACTUATORS: list[tuple[str, str, str, list[tuple[str, float]]]] = [
    ("iliacus", "IL", "iliacus", []),
    ("psoas", "IL", "psoas", []),
    ("glut_max", "GMAX", "glut_max2", [("glut_max1", 1.0), ("glut_max3", 1.0)]),
    ("add_mag", "GMAX", "add_mag3", [("add_mag1", 1.0), ("add_mag2", 1.0)]),
    ("glut_med_ant", "GMED", "glut_med1", [("glut_med2", 0.5)]),
    ("glut_med_post", "GMED", "glut_med3", [("glut_med2", 0.5)]),
    ("vas_med", "VAS", "vas_med", []),
    ("vas_int", "VAS", "vas_int", []),
    ("vas_lat", "VAS", "vas_lat", []),
    ("rect_fem", "RF", "rect_fem", []),
    ("med_ham", "HAM", "semimem", [("semiten", 1.0)]),
    ("bifemlh", "HAM", "bifemlh", []),
    ("bifemsh", "BFsh", "bifemsh", []),
    ("med_gas", "GAS", "med_gas", []),
    ("lat_gas", "GAS", "lat_gas", []),
    ("soleus", "SOL", "soleus", []),
    ("tib_post", "SOL", "tib_post", []),
    ("tib_ant", "TA", "tib_ant", []),
    ("per_tert", "TA", "per_tert", []),
    ("per_long", "PR", "per_long", []),
    ("per_brev", "PR", "per_brev", []),
    ("flex_dig", "FLXDG", "flex_dig", []),
    ("flex_hal", "FLXDG", "flex_hal", []),
    ("ext_dig", "EXTDG", "ext_dig", []),
    ("ext_hal", "EXTDG", "ext_hal", []),
]

# jumper MTU -> (DynamicJumperModel actuator, the gait2392 muscles whose summed Fmax it lumps;
# the lumping is that model's: e.g. its vas_int carries 5000 N for gait2392's three vasti)
_VASTI = ("vas_med", "vas_int", "vas_lat")
JUMPING_SOURCES: dict[str, tuple[str, tuple[str, ...]]] = {
    **dict.fromkeys(_VASTI, ("vas_int", _VASTI)),
    **dict.fromkeys(("med_gas", "lat_gas"), ("med_gas", ("med_gas", "lat_gas"))),
    "soleus": ("soleus", ("soleus",)),
    **dict.fromkeys(("med_ham", "bifemlh"), ("bifemlh", ("semimem", "semiten", "bifemlh"))),
}

# path point classes the jumper reads besides fixed points (see the module docstring)
_READ_KINDS = ("ConditionalPathPoint", "MovingPathPoint")

# gait2392 coordinate -> jumper joint (same sign conventions)
COORD_MAP = {"knee_angle": "knee", "hip_flexion": "hip", "ankle_angle": "ankle", "mtp_angle": "toe"}


def mass_properties(body: OsimBody) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, COM, 3x3 inertia about the COM) of a gait2392 body."""
    ixx, iyy, izz, ixy, ixz, iyz = body.inertia_kgm2
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return body.mass_kg, np.array(body.com_m), inertia


def parent_offset(osim: OsimModel, joint: str) -> np.ndarray:
    """Position (m) of joint ``joint``'s parent frame in its parent body."""
    return np.array(osim.joints[joint].parent.translation)


def combine(parts: list[tuple[float, np.ndarray, np.ndarray]]):
    """Mass, COM and inertia about the COM of rigidly joined parts (m, com, I_com)."""
    m = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / m
    inertia = np.zeros((3, 3))
    for mi, ci, ii in parts:
        d = ci - com
        inertia += ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return m, com, inertia


def jumping_strength(
    osim: OsimModel, jumping: OsimMuscleTable, name: str, side: str
) -> tuple[float, float, str] | None:
    """(Fmax factor, l_opt factor, note) for jumper MTU ``name`` from the jumping model, or None
    if it keeps gait2392's values (see the module docstring)."""
    if name not in JUMPING_SOURCES:
        return None
    actuator, lumped = JUMPING_SOURCES[name]
    if f"{actuator}_{side}" not in jumping:
        raise ValueError(f"jumping model has no actuator {actuator}_{side}")
    src = jumping[f"{actuator}_{side}"]
    gait_act = osim.muscles[f"{actuator}_{side}"]
    lopt, lts = src.optimal_fiber_length, src.tendon_slack_length
    gait_lopt, gait_lts = gait_act.optimal_fiber_length, gait_act.tendon_slack_length
    if abs(lopt + lts - gait_lopt - gait_lts) > 1e-3:
        raise ValueError(f"{actuator}_{side}: l_opt + tendon slack differs from gait2392's")
    f_factor = src.max_isometric_force / sum(
        osim.muscles[f"{m}_{side}"].max_isometric_force for m in lumped
    )
    l_factor = lopt / gait_lopt
    return (
        f_factor,
        l_factor,
        (
            f"Fmax x {f_factor:.4f}, l_opt x {l_factor:.4f} from "
            f"{actuator}_{side} of DynamicJumperModel.osim "
            "(Anderson & Pandy 1999)"
        ),
    )


def fit_knee_centre(osim: OsimModel, side: str) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares fixed knee centre: c_f (femur frame) and c_t (tibia frame), 2-D, metres.

    Minimises sum_i |p(th_i) + R(th_i) c_t - c_f|^2 where p(th) is gait2392's tibia origin in
    the femur frame (translation splines) and R(th) the rotation by th about z.
    """
    knee = osim.joints[f"knee_{side}"]
    sx, sy = (knee.transform_axis(t).function for t in ("translation1", "translation2"))
    sx, sy = (fmm_spline(np.array(f.x), np.array(f.y)) for f in (sx, sy))
    th = np.linspace(*KNEE_FIT_RANGE_RAD, 121)
    rows, rhs = [], []
    for t in th:
        c, s = np.cos(t), np.sin(t)
        # unknowns (ctx, cty, cfx, cfy): R c_t - c_f = -p
        rows += [[c, -s, -1.0, 0.0], [s, c, 0.0, -1.0]]
        rhs += [-float(sx(t)), -float(sy(t))]
    sol, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    resid = np.array(rows) @ sol - np.array(rhs)
    rms = float(np.sqrt(np.mean(resid.reshape(-1, 2) ** 2 @ np.ones(2))))
    return sol[2:], sol[:2], rms


KEEP_Z = True  # set by --drop-z


def z0(p: np.ndarray) -> np.ndarray:
    """Keep the mediolateral coordinate (default) or project onto z = 0 (--drop-z)."""
    return np.array([p[0], p[1], p[2] if KEEP_Z else 0.0])


def build(osim_path: Path, out_root: Path, strength_path: Path | None = None) -> dict:
    osim = read_osim_model(osim_path)
    jumping = read_osim_muscles(strength_path) if strength_path is not None else None
    s_len = SUBJECT_HEIGHT_M / SOURCE_HEIGHT_M
    m_src = sum(b.mass_kg for b in osim.bodies.values())
    s_mass = SUBJECT_MASS_KG / m_src
    s_inertia = s_mass * s_len**2
    s_force = s_mass ** (2.0 / 3.0)

    segments = []  # dicts: name, parent, joint, joint_xyz, lower, upper, mass, com, inertia
    body_map: dict[str, tuple[str, np.ndarray]] = {}  # gait body -> (segment, offset) ; calcn
    pelvis, torso = (mass_properties(osim.bodies[b]) for b in ("pelvis", "torso"))
    back = parent_offset(osim, "back")
    m, com, inertia = combine(
        [(pelvis[0], pelvis[1], pelvis[2]), (torso[0], torso[1] + back, torso[2])]
    )
    segments.append(
        dict(
            name="trunk",
            parent=None,
            joint=None,
            xyz=None,
            lim=None,
            mass=m,
            com=com,
            inertia=inertia,
            src="pelvis + torso (HAT)",
        )
    )
    body_map["pelvis"] = ("trunk", np.zeros(3))
    body_map["torso"] = ("trunk", back)
    knee_info = {}
    for side in ("r", "l"):
        c_f, c_t, rms = fit_knee_centre(osim, side)
        knee_info[side] = (c_f, c_t, rms)
        c_f3, c_t3 = np.r_[c_f, 0.0], np.r_[c_t, 0.0]
        ankle_in_tibia = parent_offset(osim, f"ankle_{side}")
        subtalar = parent_offset(osim, f"subtalar_{side}")  # calcn origin in talus
        mtp = parent_offset(osim, f"mtp_{side}")  # toes origin in calcn
        mid = np.array([MIDFOOT_FRACTION * mtp[0], MIDFOOT_Y_CALCN_M, 0.0])  # in calcn

        fem, tib, tal, cal, toe = (
            mass_properties(osim.bodies[f"{b}_{side}"])
            for b in ("femur", "tibia", "talus", "calcn", "toes")
        )
        # calcn split at x = mid[0]
        length = mtp[0]
        lh, lm = mid[0], length - mid[0]
        mh, mm = cal[0] * lh / length, cal[0] * lm / length
        xh, xm = lh / 2.0, mid[0] + lm / 2.0
        shift = cal[1][0] - (mh * xh + mm * xm) / cal[0]
        ch = np.array([xh + shift, cal[1][1], cal[1][2]])
        cm = np.array([xm + shift, cal[1][1], cal[1][2]])
        par = np.zeros((3, 3))
        for mi, ci in ((mh, ch), (mm, cm)):
            d = ci - cal[1]
            par += mi * (d @ d * np.eye(3) - np.outer(d, d))
        resid = np.clip(np.diag(cal[2] - par), 1e-6, None)
        wh = mh * lh**2 / (mh * lh**2 + mm * lm**2)
        ih, im = np.diag(wh * resid), np.diag((1.0 - wh) * resid)
        # hindfoot frame = talus frame (origin at the ankle centre); calcn origin at `subtalar`
        hm, hcom, hin = combine([(tal[0], tal[1], tal[2]), (mh, ch + subtalar, ih)])
        jl = {
            k: np.array(osim.joints[f"{j}_{side}"].coordinate(f"{k}_{side}").range)
            for j, k in (
                ("hip", "hip_flexion"),
                ("knee", "knee_angle"),
                ("ankle", "ankle_angle"),
                ("mtp", "mtp_angle"),
            )
        }
        segments += [
            dict(
                name=f"thigh_{side}",
                parent="trunk",
                joint=f"hip_{side}",
                xyz=parent_offset(osim, f"hip_{side}"),
                lim=jl["hip_flexion"],
                mass=fem[0],
                com=fem[1],
                inertia=fem[2],
                src=f"femur_{side}",
            ),
            dict(
                name=f"shank_{side}",
                parent=f"thigh_{side}",
                joint=f"knee_{side}",
                xyz=c_f3,
                lim=jl["knee_angle"],
                mass=tib[0],
                com=tib[1] - c_t3,
                inertia=tib[2],
                src=f"tibia_{side} (origin moved to the fitted knee centre)",
            ),
            dict(
                name=f"hindfoot_{side}",
                parent=f"shank_{side}",
                joint=f"ankle_{side}",
                xyz=ankle_in_tibia - c_t3,
                lim=jl["ankle_angle"],
                mass=hm,
                com=hcom,
                inertia=hin,
                src=f"talus_{side} + rear {MIDFOOT_FRACTION:.0%} of calcn_{side}",
            ),
            dict(
                name=f"midfoot_{side}",
                parent=f"hindfoot_{side}",
                joint=f"midfoot_{side}",
                xyz=subtalar + mid,
                lim=np.array(MIDFOOT_RANGE_RAD),
                mass=mm,
                com=cm - mid,
                inertia=im,
                src=f"front of calcn_{side}",
            ),
            dict(
                name=f"toes_{side}",
                parent=f"midfoot_{side}",
                joint=f"toe_{side}",
                xyz=mtp - mid,
                lim=jl["mtp_angle"],
                mass=toe[0],
                com=toe[1],
                inertia=toe[2],
                src=f"toes_{side}",
            ),
        ]
        body_map[f"femur_{side}"] = (f"thigh_{side}", np.zeros(3))
        body_map[f"tibia_{side}"] = (f"shank_{side}", -c_t3)
        body_map[f"talus_{side}"] = (f"hindfoot_{side}", np.zeros(3))
        body_map[f"calcn_{side}"] = ("calcn", np.zeros(3))  # resolved per point below
        body_map[f"toes_{side}"] = (f"toes_{side}", np.zeros(3))
        body_map[f"_calcn_split_{side}"] = (
            "",
            np.r_[mid[0], subtalar[0], subtalar[1], mid[1], subtalar[2], mid[2]],
        )

    def map_point(body: str, loc: np.ndarray) -> tuple[str, np.ndarray]:
        """gait2392 (body, location) -> (jumper segment, location), unscaled, z dropped."""
        if body.startswith("calcn_"):
            side = body[-1]
            xm, sx, sy, my, sz, sz_mid = body_map[f"_calcn_split_{side}"][1]
            if loc[0] < xm:
                return f"hindfoot_{side}", z0(loc + np.array([sx, sy, sz]))
            return f"midfoot_{side}", z0(loc - np.array([xm, my, sz_mid]))
        seg, off = body_map[body]
        return seg, z0(loc + off)

    # ---------------- muscles ----------------
    muscles, points, moving = [], [], []
    for side in ("r", "l"):
        for name, group, rep, extra in ACTUATORS:
            src = osim.muscles[f"{rep}_{side}"]
            if any(u.kind not in _READ_KINDS for u in src.unsupported):
                raise ValueError(f"{src.name}: path point classes other than {_READ_KINDS}")
            fmax = src.max_isometric_force + sum(
                share * osim.muscles[f"{o}_{side}"].max_isometric_force for o, share in extra
            )
            note = f"{rep}_{side}" + "".join(f" + {share:g} {o}_{side} Fmax" for o, share in extra)
            jname = f"{name}_{side}"
            lopt, lts = src.optimal_fiber_length, src.tendon_slack_length
            strength = jumping_strength(osim, jumping, name, side) if jumping is not None else None
            if strength is not None:
                f_factor, l_factor, how = strength
                fmax, lopt, lts = fmax * f_factor, lopt * l_factor, lopt + lts - lopt * l_factor
                note = f"{note}; {how}"
            muscles.append(
                dict(
                    name=jname,
                    group=group,
                    side=side,
                    fmax_N=fmax * s_force,
                    l_opt_m=lopt * s_len,
                    tendon_slack_m=lts * s_len,
                    pennation_rad=src.pennation_angle_at_optimal,
                    vmax_lopt_per_s=src.max_contraction_velocity,
                    source=f"{note}; {CITE}; scaled",
                )
            )
            order = 0
            for p in src.points:
                if isinstance(p, OsimConditionalPoint) and not p.range[0] <= 0.0 <= p.range[1]:
                    continue
                if isinstance(p, OsimMovingPoint):
                    seg, off = body_map[p.body]
                    kn, xv = np.array(p.x_location.x), np.array(p.x_location.y)
                    kn2, yv = np.array(p.y_location.x), np.array(p.y_location.y)
                    if not np.allclose(kn, kn2):
                        raise ValueError(f"{jname}: x and y splines on different knots")
                    coord = p.x_coordinate.rsplit("_", 1)[0]
                    joint = f"{COORD_MAP[coord]}_{side}"
                    xv_s = (xv + off[0]) * s_len
                    yv_s = (yv + off[1]) * s_len
                    x0 = float(fmm_spline(kn, xv_s)(0.0))
                    y0 = float(fmm_spline(kn, yv_s)(0.0))
                    zv = float(np.mean(p.z_location.y)) + off[2] if KEEP_Z else 0.0
                    points.append(
                        dict(
                            muscle=jname,
                            order=order,
                            segment=seg,
                            x_m=x0,
                            y_m=y0,
                            z_m=zv * s_len,
                            moving_coordinate=joint,
                        )
                    )
                    for k, xvi, yvi in zip(kn, xv_s, yv_s, strict=True):
                        moving.append(
                            dict(muscle=jname, order=order, axis="x", knot_rad=k, value_m=xvi)
                        )
                        moving.append(
                            dict(muscle=jname, order=order, axis="y", knot_rad=k, value_m=yvi)
                        )
                else:
                    seg, loc = map_point(p.body, np.array(p.location))
                    points.append(
                        dict(
                            muscle=jname,
                            order=order,
                            segment=seg,
                            x_m=loc[0] * s_len,
                            y_m=loc[1] * s_len,
                            z_m=loc[2] * s_len,
                            moving_coordinate="",
                        )
                    )
                order += 1

    # ---------------- write ----------------
    (out_root / "data").mkdir(parents=True, exist_ok=True)
    (out_root / "urdf").mkdir(parents=True, exist_ok=True)
    scaling = (
        f"lengths x {s_len:.6f} (= {SUBJECT_HEIGHT_M} m / {SOURCE_HEIGHT_M} m); masses x "
        f"{s_mass:.6f} (= {SUBJECT_MASS_KG} kg / {m_src:.4f} kg); inertias x "
        f"{s_inertia:.6f} (mass ratio x length ratio^2)"
    )
    header_common = [
        "Generated by studies/build_jumper_data.py from " + CITE + ".",
        "Subject: female, 1.62 m, 71.2 kg (McGowan, Neptune & Herzog 2013).",
        "Scaling: " + scaling + ".",
        (
            "Planar: all joints about +z; z (mediolateral) of points kept from gait2392, so it is "
            "constant and MTU lengths are 3-D."
            if KEEP_Z
            else "Planar: 3-D points projected on the sagittal x-y plane by dropping z."
        ),
    ]
    seg_rows = []
    for sgm in segments:
        xyz = sgm["xyz"] if sgm["xyz"] is not None else np.zeros(3)
        lim = sgm["lim"] if sgm["lim"] is not None else (np.nan, np.nan)
        inertia = sgm["inertia"] * s_inertia
        seg_rows.append(
            dict(
                segment=sgm["name"],
                parent=sgm["parent"] or "",
                joint=sgm["joint"] or "root_joint",
                joint_x_m=xyz[0] * s_len,
                joint_y_m=xyz[1] * s_len,
                joint_z_m=(xyz[2] if KEEP_Z else 0.0) * s_len,
                lower_rad=lim[0],
                upper_rad=lim[1],
                mass_kg=sgm["mass"] * s_mass,
                com_x_m=sgm["com"][0] * s_len,
                com_y_m=sgm["com"][1] * s_len,
                com_z_m=(sgm["com"][2] if KEEP_Z else 0.0) * s_len,
                ixx_kg_m2=inertia[0, 0],
                iyy_kg_m2=inertia[1, 1],
                izz_kg_m2=inertia[2, 2],
                ixy_kg_m2=inertia[0, 1],
                source=sgm["src"] + "; " + CITE,
            )
        )
    c_f, c_t, rms = knee_info["r"]
    write_csv(
        out_root / "data" / "jumper_anthropometry.csv",
        seg_rows,
        header_common
        + [
            "Joint position in the parent segment frame; COM in the segment frame; inertia about the",  # noqa: E501
            "COM in segment axes. Joint limits from gait2392 coordinate ranges (midfoot assumed",
            f"{MIDFOOT_RANGE_RAD} rad). Knee: revolute at the least-squares centre of gait2392's",
            f"knee motion over {KNEE_FIT_RANGE_RAD} rad: femur ({c_f[0]:.5f}, {c_f[1]:.5f}) m,",
            f"tibia ({c_t[0]:.5f}, {c_t[1]:.5f}) m (unscaled), rms residual {rms * 1000:.2f} mm.",
            f"Midfoot joint at {MIDFOOT_FRACTION:.0%} of the heel-MTP distance of calcn, "
            f"{MIDFOOT_Y_CALCN_M} m above the calcn origin (unscaled); calcn mass split by length.",
            "Lumbar and subtalar joints locked at 0; trunk = pelvis + torso (head-arms-trunk).",
        ],
    )
    write_csv(
        out_root / "data" / "jumper_muscles.csv",
        muscles,
        header_common
        + [
            "25 MTUs per leg in the 13 excitation groups of McGowan et al. 2013:",
            "IL: iliacus, psoas | GMAX: glut_max (glut_max2 path, Fmax of glut_max1-3),",
            "add_mag (add_mag3 path, Fmax of add_mag1-3) | GMED: glut_med_ant (glut_med1 + half",
            "glut_med2 Fmax), glut_med_post (glut_med3 + half glut_med2 Fmax) | VAS: vas_med,",
            "vas_int, vas_lat | RF: rect_fem | HAM: med_ham (semimem path, Fmax of semimem +",
            "semiten), bifemlh | BFsh: bifemsh | GAS: med_gas, lat_gas | SOL: soleus, tib_post |",
            "TA: tib_ant, per_tert | PR: per_long, per_brev | FLXDG: flex_dig, flex_hal |",
            "EXTDG: ext_dig, ext_hal. Lumped MTUs keep the l_opt/tendon slack of the path part.",
            f"l_opt, tendon slack x {s_len:.6f}; Fmax x {s_force:.6f} (mass ratio^(2/3));",
            "pennation and vmax (10 l_opt/s, gait2392 Thelen default) unchanged.",
        ]
        + (
            [
                "Jumping strength: VAS, GAS, soleus and HAM take Fmax and l_opt (tendon slack shortened,",  # noqa: E501
                "l_opt + slack kept) from Anderson & Pandy's (1999) jumping model DynamicJumperModel.osim",  # noqa: E501
                "(factors in each row's source; studies/build_jumper_data.py --strength-from).",
            ]
            if jumping is not None
            else []
        ),
    )
    write_csv(
        out_root / "data" / "jumper_muscle_paths.csv",
        points,
        header_common
        + [
            "Path points in the jumper segment frames (see jumper_anthropometry.csv), metres.",
            "No wrapping surfaces (gait2392 has none). Conditional via points active in upright",
            "standing (all coordinates 0) are kept always active; the others (deep-flexion",
            "quadriceps points) are dropped. moving_coordinate: a joint whose angle moves the",
            "point (knots in jumper_moving_points.csv); x_m, y_m then give the position at 0.",
        ],
    )
    write_csv(
        out_root / "data" / "jumper_moving_points.csv",
        moving,
        header_common
        + [
            "Knee-angle splines of the quadriceps insertion (patella) points in the shank frame,",
            "from gait2392 MovingPathPoint SimmSplines (evaluate with Forsythe-Malcolm-Moler end",
            "conditions, histmuscle.model.paths.fmm_spline). knot_rad: knee angle (flexion < 0).",
        ],
    )
    write_urdf(out_root / "urdf" / "jumper.urdf", seg_rows, header_common)
    return dict(segments=seg_rows, muscles=muscles, knee=knee_info)


def write_csv(path: Path, rows: list[dict], header: list[str]) -> None:
    with path.open("w", newline="") as fh:
        for line in header:
            fh.write(f"# {line}\n")
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in r.items()})


MIN_BOX_SIDE_M = 0.01
"""Thinnest side of a visual box, m (the toes' inertia gives a flat plate of zero height)."""


def inertia_box(r: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The uniform box with a segment's mass and inertia: ``(size, xyz, rpy)``.

    The box is centred at the COM with its edges along the principal axes of the inertia
    about the COM (each axis assigned to the segment axis it is closest to, right-handed);
    side ``a_i = sqrt(6 (I_j + I_k - I_i) / m)`` for principal moments ``I_i``, at least
    :data:`MIN_BOX_SIDE_M`. ``rpy`` is the URDF roll-pitch-yaw of the principal axes.
    """
    inertia = np.array(
        [
            [r["ixx_kg_m2"], r["ixy_kg_m2"], 0.0],
            [r["ixy_kg_m2"], r["iyy_kg_m2"], 0.0],
            [0.0, 0.0, r["izz_kg_m2"]],
        ]
    )
    moments, axes = np.linalg.eigh(inertia)
    order = [int(np.argmax(np.abs(axes[i]))) for i in range(3)]
    axes, moments = axes[:, order], moments[order]
    axes *= np.sign(np.diag(axes))
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    total = moments.sum()
    size = np.sqrt(np.maximum(6.0 * (total - 2.0 * moments) / r["mass_kg"], 0.0))
    size = np.maximum(size, MIN_BOX_SIDE_M)
    roll = np.arctan2(axes[2, 1], axes[2, 2])
    pitch = np.arcsin(np.clip(-axes[2, 0], -1.0, 1.0))
    yaw = np.arctan2(axes[1, 0], axes[0, 0])
    xyz = np.array([r["com_x_m"], r["com_y_m"], r["com_z_m"]])
    return size, xyz, np.array([roll, pitch, yaw]) + 0.0


def write_urdf(path: Path, seg_rows: list[dict], header: list[str]) -> None:
    lines = (
        ['<?xml version="1.0"?>', "<!--"]
        + [f"  {h}" for h in header]
        + [
            "  Planar jumper: all joints revolute about +z; the floating base (PX, PY, RZ) is added",  # noqa: E501
            "  by histmuscle.model.body.load_body. Segment data: data/jumper_anthropometry.csv.",
            "  Visual: per link the uniform box of the link's mass and inertia, centred at its",
            "  COM along the principal axes (no collision geometry; contact is in",
            "  data/jumper_contact_points.csv).",
            "-->",
            '<robot name="jumper">',
        ]
    )
    for r in seg_rows:
        lines += [
            f'  <link name="{r["segment"]}">',
            "    <inertial>",
            f'      <origin xyz="{r["com_x_m"]:.8g} {r["com_y_m"]:.8g} {r["com_z_m"]:.8g}" '
            'rpy="0 0 0"/>',
            f'      <mass value="{r["mass_kg"]:.8g}"/>',
            f'      <inertia ixx="{r["ixx_kg_m2"]:.8g}" ixy="{r["ixy_kg_m2"]:.8g}" ixz="0" '
            f'iyy="{r["iyy_kg_m2"]:.8g}" iyz="0" izz="{r["izz_kg_m2"]:.8g}"/>',
            "    </inertial>",
        ]
        size, xyz, rpy = inertia_box(r)
        lines += [
            "    <visual>",
            f'      <origin xyz="{xyz[0]:.8g} {xyz[1]:.8g} {xyz[2]:.8g}" '
            f'rpy="{rpy[0]:.8g} {rpy[1]:.8g} {rpy[2]:.8g}"/>',
            "      <geometry>",
            f'        <box size="{size[0]:.6g} {size[1]:.6g} {size[2]:.6g}"/>',
            "      </geometry>",
            "    </visual>",
            "  </link>",
        ]
    for r in seg_rows:
        if not r["parent"]:
            continue
        lines += [
            f'  <joint name="{r["joint"]}" type="revolute">',
            f'    <parent link="{r["parent"]}"/>',
            f'    <child link="{r["segment"]}"/>',
            f'    <origin xyz="{r["joint_x_m"]:.8g} {r["joint_y_m"]:.8g} {r["joint_z_m"]:.8g}" '
            'rpy="0 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{r["lower_rad"]:.8g}" upper="{r["upper_rad"]:.8g}" '
            'effort="1000" velocity="50"/>',
            "  </joint>",
        ]
    lines.append("</robot>")
    path.write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("osim", type=Path, help="path to gait2392_thelen2003muscle.osim")
    ap.add_argument("--out-root", type=Path, default=ROOT, help="root for data/ and urdf/")
    ap.add_argument(
        "--strength-from",
        type=Path,
        help="DynamicJumperModel.osim: take the jumping model's strength for VAS, "
        "GAS, soleus and HAM (see the module docstring)",
    )
    ap.add_argument(
        "--drop-z",
        action="store_true",
        help="project every point onto z = 0 (pure sagittal projection)",
    )
    args = ap.parse_args(argv)
    global KEEP_Z
    KEEP_Z = not args.drop_z
    if not args.osim.is_file():
        ap.error(f"no such file: {args.osim}")
    if args.strength_from is not None and not args.strength_from.is_file():
        ap.error(f"no such file: {args.strength_from}")
    info = build(args.osim, args.out_root, args.strength_from)
    tot = sum(r["mass_kg"] for r in info["segments"])
    c_f, c_t, rms = info["knee"]["r"]
    print(
        f"segments: {len(info['segments'])}, total mass {tot:.4f} kg, "
        f"MTUs: {len(info['muscles'])}; knee centre fit rms {rms * 1000:.2f} mm"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
