"""The whole-body jumper as parameters: :class:`JumperModel`.

Like ``pin.Model``, it holds what does not change during a simulation (body, MTU paths, contact,
passive joint torques, the muscle plugin and its parameters, the state and excitation layouts)
and nothing that does: the evaluators (:class:`histmuscle.simulate.reference.Jumper`, numpy and
Pinocchio; :class:`histmuscle.simulate.compiled.CompiledJumper`, one CasADi graph) each take a
model and keep their own workspace, counters and caches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np
import pinocchio as pin

from histmuscle.model.body import Body, load_body
from histmuscle.model.contact import ContactModel, ContactParams, ContactPointTable
from histmuscle.model.excitations import GROUPS, ExcitationPattern
from histmuscle.model.paths import MusclePaths, MuscleTable, load_muscle_table
from histmuscle.model.posture import JointPassive
from histmuscle.muscles import registry
from histmuscle.muscles.base import MuscleModel
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.state import MuscleStateLayout
from histmuscle.resources import data_file

__all__ = ["JumperModel"]


@cache
def _default_body() -> Body:
    return load_body()


@dataclass(frozen=True, eq=False)
class JumperModel:
    """Set-up of one whole-body simulation (immutable; built by :meth:`build`).

    Attributes:
        plugin: the muscle model (a registered plugin instance).
        body: the skeleton; ``pin_model`` is its ``pin.Model`` (a copy without gravity when
            ``gravity_on`` is False).
        table: the 50 MTUs' parameters; ``params`` the plugin's view of them, ``paths`` their
            path points.
        contact: the foot-ground contact model; ``passive``: the passive joint torques.
        muscles_on, contact_on, passive_on: False switches that force source off (tests).
        layout: the muscle-state layout of ``plugin`` over the MTUs.
        nq, nv, n_mtu, n_y: sizes (``n_y = nq + nv + layout.size``); ``mass_kg``: total mass.
    """

    plugin: MuscleModel
    body: Body
    pin_model: pin.Model
    table: MuscleTable
    contact: ContactModel
    passive: JointPassive
    muscles_on: bool = True
    contact_on: bool = True
    passive_on: bool = True
    paths: MusclePaths = field(init=False)
    params: MuscleParams = field(init=False)
    layout: MuscleStateLayout = field(init=False)
    passive_arrays: tuple[np.ndarray, ...] = field(init=False)
    nq: int = field(init=False)
    nv: int = field(init=False)
    n_mtu: int = field(init=False)
    n_y: int = field(init=False)
    mass_kg: float = field(init=False)

    def __post_init__(self) -> None:
        t, m = self.table, self.pin_model
        paths = MusclePaths(self.body, t)
        derived = {
            "paths": paths,
            "params": MuscleParams(
                t.names, t.fmax_N, t.l_opt_m, t.tendon_slack_m, t.pennation_rad, t.vmax_lopt_per_s
            ),
            "layout": MuscleStateLayout.of(self.plugin, t.n),
            "passive_arrays": self.passive.arrays(self.body),
            "nq": m.nq,
            "nv": m.nv,
            "n_mtu": t.n,
            "mass_kg": float(sum(i.mass for i in m.inertias)),
        }
        derived["n_y"] = m.nq + m.nv + derived["layout"].size
        for k, v in derived.items():
            object.__setattr__(self, k, v)

    @classmethod
    def build(
        cls,
        muscle_model: str | MuscleModel,
        body: Body | None = None,
        table: MuscleTable | None = None,
        contact_params: ContactParams | None = None,
        passive: JointPassive | None = None,
        muscles_on: bool = True,
        contact_on: bool = True,
        gravity_on: bool = True,
        passive_on: bool = True,
    ) -> JumperModel:
        """The jumper with ``muscle_model`` (registry name or plugin instance) and the shipped
        body, MTU table, contact parameters and passive torques unless given."""
        plugin = registry.get(muscle_model) if isinstance(muscle_model, str) else muscle_model
        body = body if body is not None else _default_body()
        pin_model = body.model
        if not gravity_on:
            pin_model = pin_model.copy()
            pin_model.gravity.linear = np.zeros(3)
        contact = ContactModel(
            pin_model,
            ContactPointTable.from_csv(data_file("jumper_contact_points.csv")),
            contact_params
            if contact_params is not None
            else ContactParams.from_json(data_file("contact_default.json")),
        )
        return cls(
            plugin,
            body,
            pin_model,
            table if table is not None else load_muscle_table(),
            contact,
            passive if passive is not None else JointPassive(),
            muscles_on,
            contact_on,
            passive_on,
        )

    @property
    def all_forces_on(self) -> bool:
        """True if every force source (muscles, contact, passive torques, gravity) is on."""
        return (
            self.muscles_on
            and self.contact_on
            and self.passive_on
            and self.pin_model.gravity.linear[1] != 0.0
        )

    def excitation_columns(self, pattern: ExcitationPattern) -> np.ndarray:
        """The column of ``pattern`` that excites each MTU (both legs share a group's column
        unless the pattern has per-side groups: :meth:`ExcitationPattern.columns`)."""
        cols = {s: pattern.columns(s) for s in set(self.table.sides)}
        gi = {g: i for i, g in enumerate(GROUPS)}
        return np.array(
            [cols[s][gi[g]] for g, s in zip(self.table.groups, self.table.sides, strict=True)],
            dtype=np.intp,
        )
