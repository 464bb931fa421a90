"""Coupled train-track simulation, by stage: the scenario, vehicles, train and irregularity (this folder) ->
tracks/ (modal track models) -> step/ (coupling, Newmark, contact, the compiled step and its tangent) ->
outputs/ (window, indices, results); studies/ (sensitivities, design, optimisation, sweeps) run it.

The Python API: ``runtime.simulate(scenario)`` returns the results as an ``xarray.Dataset``;
``runtime.sensitivity(scenario, wrt=[...], of=[...])`` the gradients of rms outputs as a dict;
``runtime.casadi_function(scenario, wrt=[...], of=[...])`` the same as a casadi.Function for design studies;
``scenario`` is a path, TOML text, or a dict of the scenario tables.
"""


def simulate(scenario, **options):
    """Run a scenario (path, TOML text or dict); see :mod:`runtime.simulation`."""
    from runtime.simulation import simulate as run

    return run(scenario, **options)


def sensitivity(scenario, wrt, of, **options):
    """Values, gradients and elasticities of rms outputs; see :mod:`runtime.studies.sensitivities`."""
    from runtime.studies.sensitivities import sensitivity as run

    return run(scenario, wrt, of, **options)


def casadi_function(scenario, wrt, of, **options):
    """The simulation as a casadi.Function of the parameters ``wrt`` to the outputs ``of``, with the
    sensitivities' derivatives; see :mod:`runtime.studies.design`."""
    from runtime.studies.design import casadi_function as make

    return make(scenario, wrt, of, **options)
