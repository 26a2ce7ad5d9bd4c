"""Controllers for the FES virtual patient. Pure Python and numpy: nothing of MuJoCo or rerun."""
