"""Trajectory-optimisation formulations (CasADi)."""
