"""Direct-collocation building blocks (CasADi) on the very same model as the forward simulator.

The symbolic body it builds on (CasADi dynamics generated from the ``pin.Model``) is
:mod:`histmuscle.model.symbolic_body`, shared with the compiled forward engine.

* :mod:`histmuscle.collocation.model`: the symbolic jumper (node dynamics, paths, COM);
* :mod:`histmuscle.collocation.transcription`: the NLPs (variables, bounds, defects,
  objectives) on the meshes of :mod:`histmuscle.collocation.mesh`;
* :mod:`histmuscle.collocation.guess`: warm starts; :mod:`histmuscle.collocation.solver`:
  IPOPT; :mod:`histmuscle.collocation.run`: the driver writing a run folder;
* :mod:`histmuscle.collocation.path_surrogates`: polynomial MTU-length surrogates with
  analytic moment arms (an optional, less accurate path model), evaluated with numpy or
  CasADi through the math namespace.

Importing this package does not import CasADi (OpenSim and CasADi cannot share a process);
the submodules import it when they are used.
"""

from __future__ import annotations

__all__ = ["path_surrogates"]
