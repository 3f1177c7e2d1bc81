"""Direct-collocation building blocks (CasADi) on the very same model as the forward simulator.

* :mod:`histmuscle.collocation.symbolic_body`: a symbolic planar multibody generated from the
  ``pin.Model`` (kinematics, centre of mass, inverse dynamics, mass matrix, contact, the
  exact MTU path lengths).
* :mod:`histmuscle.collocation.path_surrogates`: polynomial MTU-length surrogates with
  analytic moment arms (an optional, less accurate path model), evaluated with numpy or
  CasADi through the math namespace.

Importing this package does not import CasADi (OpenSim and CasADi cannot share a process);
the submodules import it when they are used.
"""

from __future__ import annotations

__all__ = ["symbolic_body", "path_surrogates"]
