"""The jumper as an OpenSim model: the simulator's own tables written as a ``.osim`` file.

:func:`jumper_osim_records` turns the :class:`~histmuscle.model.body.Body` built from
``urdf/jumper.urdf`` and the :class:`~histmuscle.model.paths.MuscleTable` of
``data/jumper_muscles.csv`` (+ path points and moving points) into the records of
:mod:`histmuscle.io.osim_model`; :func:`export_osim` writes them.

What the model holds, and how it matches a run's ``kinematics.mot``
(:meth:`histmuscle.simulate.results.JumpTrajectory.write_opensim`):

* Bodies: the URDF links with their masses, COM and inertias (about the COM, link frame);
  body frames are the URDF link frames, so path points keep their table coordinates.
* Joints: the planar floating base ``root_joint`` (OpenSim ``PlanarJoint``, coordinates
  ``trunk_rz``, ``trunk_tx``, ``trunk_ty``: trunk frame origin at (tx, ty) in ground, rotated
  by rz about z) and one ``PinJoint`` about z per URDF revolute joint, named after it, with
  one coordinate of the same name (``hip_r``, ``knee_r``, ...). The coordinate names are the
  column names of ``kinematics.mot``; the signs are the simulator's (rotation about +z,
  x forward, y up; knee flexion negative). The ``.mot`` holds degrees (``inDegrees=yes``)
  for the rotations and metres for ``trunk_tx``/``trunk_ty``: OpenSim converts on loading a
  motion (GUI, ``Storage`` + ``convertDegreesToRadians``). Ranges are the URDF limits
  (trunk: +-5 m, +-pi rad); coordinates are unclamped.
* Muscles: one per MTU with the table's Fmax, l_opt, tendon slack length, pennation and
  vmax, the activation time constants and tendon / passive fibre strains of
  :mod:`histmuscle.muscles.params` (the defaults the simulator uses), and the path points
  of the table in their segment frames. Moving points (the quadriceps insertions, splines
  of the knee angle) are written as OpenSim ``MovingPathPoint`` with ``SimmSpline``
  locations: OpenSim's spline has the same end conditions as
  :func:`histmuscle.model.paths.fmm_spline`, so the path lengths are the simulator's. There
  are no wrapping surfaces (the simulator's paths are straight lines between points) and
  no contact elements, passive joint torques or visual geometry.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from histmuscle.io.osim import OsimBody, OsimCoordinate
from histmuscle.io.osim_model import (
    OsimJointSpec,
    OsimMuscleSpec,
    OsimPointSpec,
    write_osim_model,
)
from histmuscle.model.body import ROOT_JOINT_NAME, Body, load_body
from histmuscle.model.paths import MuscleTable, load_muscle_table
from histmuscle.muscles import params as mp

__all__ = ["export_osim", "jumper_osim_records"]

TRUNK_TRANSLATION_RANGE_M = (-5.0, 5.0)
TRUNK_ROTATION_RANGE_RAD = (-np.pi, np.pi)


def _body_of_joint(model: pin.Model, jid: int) -> str:
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint == jid:
            if not frame.placement.isIdentity():
                raise ValueError(f"link {frame.name!r} is offset from its joint frame")
            return frame.name
    raise ValueError(f"joint {model.names[jid]!r} carries no link")


def _range(model: pin.Model, iq: int) -> tuple[float, float]:
    lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
    if not (np.isfinite(lo) and np.isfinite(hi) and -1e6 < lo < hi < 1e6):
        return TRUNK_ROTATION_RANGE_RAD
    return lo, hi


def jumper_osim_records(
    body: Body, table: MuscleTable
) -> tuple[list[OsimBody], list[OsimJointSpec], list[OsimMuscleSpec]]:
    """Bodies, joints and muscles of ``body`` and ``table`` as :mod:`histmuscle.io.osim_model`
    records (see the module docstring for the mapping)."""
    model = body.model
    bodies: list[OsimBody] = []
    joints: list[OsimJointSpec] = []
    link_of: dict[int, str] = {0: "ground"}
    for jid in range(1, model.njoints):
        link = _body_of_joint(model, jid)
        link_of[jid] = link
        inertia = model.inertias[jid]
        tensor = np.asarray(inertia.inertia)
        bodies.append(
            OsimBody(
                link,
                float(inertia.mass),
                tuple(float(v) for v in inertia.lever),
                (
                    float(tensor[0, 0]),
                    float(tensor[1, 1]),
                    float(tensor[2, 2]),
                    float(tensor[0, 1]),
                    float(tensor[0, 2]),
                    float(tensor[1, 2]),
                ),
            )
        )
        placement = model.jointPlacements[jid]
        location = tuple(float(v) for v in placement.translation)
        orientation = tuple(float(v) for v in pin.rpy.matrixToRpy(placement.rotation))
        iq, name = int(model.idx_qs[jid]), model.names[jid]
        names = body.coordinate_names[iq : iq + model.nqs[jid]]
        if name == ROOT_JOINT_NAME and model.nqs[jid] == 3:
            tx, ty, rz = names
            coords = (
                OsimCoordinate(rz, TRUNK_ROTATION_RANGE_RAD),
                OsimCoordinate(tx, TRUNK_TRANSLATION_RANGE_M),
                OsimCoordinate(ty, TRUNK_TRANSLATION_RANGE_M),
            )
            kind = "planar"
        elif model.nqs[jid] == 1 and model.joints[jid].shortname() == "JointModelRZ":
            coords = (OsimCoordinate(names[0], _range(model, iq)),)
            kind = "pin"
        else:
            raise ValueError(
                f"joint {name!r} ({model.joints[jid].shortname()}): only the planar base and "
                "revolute joints about z can be exported"
            )
        joints.append(
            OsimJointSpec(
                name, kind, link_of[int(model.parents[jid])], link, coords, location, orientation
            )
        )

    muscles = []
    for i, name in enumerate(table.names):
        points = tuple(
            OsimPointSpec(
                p.segment, p.position_m, p.coordinate, p.knots_rad, p.x_values_m, p.y_values_m
            )
            for p in table.paths[i]
        )
        muscles.append(
            OsimMuscleSpec(
                name,
                float(table.fmax_N[i]),
                float(table.l_opt_m[i]),
                float(table.tendon_slack_m[i]),
                float(table.pennation_rad[i]),
                float(table.vmax_lopt_per_s[i]),
                mp.DEFAULT_TAU_ACT_S,
                mp.DEFAULT_TAU_DEACT_S,
                mp.DEFAULT_TENDON_STRAIN,
                mp.DEFAULT_PASSIVE_STRAIN,
                points,
                table.groups[i],
            )
        )
    return bodies, joints, muscles


def export_osim(
    out: str | Path,
    *,
    urdf_path: str | Path | None = None,
    muscles_path: str | Path | None = None,
    muscle_class: str = "Thelen2003Muscle",
) -> Path:
    """Write the jumper as an OpenSim 4 model to ``out`` (``.osim``); returns the path.

    ``urdf_path`` / ``muscles_path`` default to the simulator's ``urdf/jumper.urdf`` and
    ``data/jumper_muscles.csv`` (read by :func:`~histmuscle.model.body.load_body` and
    :func:`~histmuscle.model.paths.load_muscle_table`); ``muscle_class`` is one of
    :data:`histmuscle.io.osim_model.MUSCLE_CLASSES`.
    """
    body = load_body(urdf_path)
    table = load_muscle_table(muscles_path)
    bodies, joints, muscles = jumper_osim_records(body, table)
    source = body.urdf_path.name if body.urdf_path is not None else "URDF"
    return write_osim_model(
        out,
        bodies,
        joints,
        muscles,
        name="jumper",
        gravity_m_s2=tuple(float(v) for v in body.model.gravity.linear),
        muscle_class=muscle_class,
        credits=(
            f"Planar jumper written by histmuscle export-osim from {source} and "
            f"{Path(muscles_path).name if muscles_path else 'jumper_muscles.csv'}"
        ),
    )
