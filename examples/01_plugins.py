"""Muscle plugins: list them, pick one by name with options, and evaluate a force.

    python examples/01_plugins.py

Every plugin computes the same musculotendon dynamics; only the history rule differs. Here a
cat soleus at full activation is put in static equilibrium at three MTU lengths and each
plugin's state rates and tendon force are evaluated once (no history yet, so all agree), then
one plugin option is changed. Prints only; writes nothing.
"""

from __future__ import annotations

import numpy as np

from histmuscle import muscles
from histmuscle.maths import NUMPY
from histmuscle.muscles.base import static_fibre_length


def main() -> None:
    # The registry: built-in plugins and any installed through the entry-point group
    # ``histmuscle.muscle_models``.
    for name in muscles.available():
        cls = muscles.get_class(name)
        print(f"{name:18s} history states {cls.history_states or '-'}")

    # Cat soleus of McGowan et al. (2013): l_opt 36 mm, tendon slack 74 mm, Fmax 28.6 N.
    p = muscles.MuscleParams(("soleus",), fmax_N=28.6, l_opt_m=0.036, tendon_slack_m=0.074)
    l_mtu = np.array([0.104, 0.110, 0.116])  # three MTU lengths, m (one muscle each)
    a = np.ones(3)
    lm = static_fibre_length(p, l_mtu[:, None], a[:, None])[:, 0]  # l_M / l_opt

    for name in ("hill", "hill_fd", "hill_fd_fe"):
        model = muscles.get(name)
        forces = []
        for k in range(3):
            states = {"activation": a[k : k + 1], "fibre_length": lm[k : k + 1]}
            states.update(model.initial_history(1))
            rates, out, _ = muscles.mtu_dynamics(
                NUMPY, model, p, 0.0, 1.0, l_mtu[k : k + 1], 0.0, states, model.initial_discrete(1)
            )
            forces.append(float(out.tendon_force_N[0]))
        print(f"{name:12s} isometric tendon force (N) at {l_mtu * 1e3} mm: {np.round(forces, 2)}")

    # Options are checked by name; unknown ones raise ValueError listing the valid ones.
    linear = muscles.get("hill_fd_fe", fe_transient_form="linear")
    print("with an option:", linear)
    try:
        muscles.get("hill_fd_fe", no_such_option=1)
    except ValueError as exc:
        print("rejected:", str(exc)[:80], "...")


if __name__ == "__main__":
    main()
