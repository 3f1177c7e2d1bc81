"""Integrators: the in situ muscle ergometer and (later) the whole-body jumper."""
