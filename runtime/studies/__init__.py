"""Studies of a scenario: sensitivities (sensitivities.py, sensitivity_report.py), the simulation as a CasADi
function (design.py) and design optimisation through it (optimize.py), parameter sweeps on Dask (sweep.py)."""
