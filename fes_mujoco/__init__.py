"""fes-mujoco: a MuJoCo virtual patient for validating closed-loop FES walking controllers."""

__version__ = "0.1.0"
