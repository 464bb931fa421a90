"""The simulation as a CasADi Function of its parameters, for design studies (``runtime.casadi_function``).

    f = runtime.casadi_function(scenario, wrt=[...], of=[...])
    y_1, ..., y_m = f(p)

p is the vector of the parameters ``wrt`` in that order (the names `vtsgen sensitivity` takes), y_k the
output ``of[k]`` as a column in car-body, wheel or probe order (runtime.sensitivity's lists). Its
derivatives are the project's own: CasADi asks the Function for its Jacobian, which is runtime.sensitivity's
gradient at the point (the tangent or the adjoint sweep of the compiled step, not finite differences), so a
Jacobian-vector product in either direction costs one sensitivity run, and CasADi forms its forward and
reverse products from it. A point is simulated once: its values and its Jacobian come from one sensitivity
run and are kept, so that IPOPT's calls at one point (the value, then the gradient) cost one run.

The Function composes with any CasADi expression (``f(p)[0] + 1e-3 * ca.sumsqr(p - p0)``, ``ca.mmax`` of an
output) and goes into ``nlpsol``; IPOPT then needs ``hessian_approximation = "limited-memory"``, since the
Function has first derivatives only. ``finite_differences=True`` gives, for a check of the derivatives, the
outputs as a Function of the relative changes s of the parameters, p = p0 + |p0| s (|p0| = 1 where p0 = 0,
``function.scale``), differentiated by CasADi's own central differences with a step of 1e-4 in s: CasADi's
step is one absolute number, and its forward differences scale it by the seed.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from modelgen.errors import InputError, Problem


def scenario_at(sc, changes: dict):
    """The scenario ``sc`` with the dotted keys ``changes`` replaced and its window held: every design is assessed
    over the samples of the start's window. The default window of a following track begins once the vehicles'
    start-up has passed, which the suspension sets (runtime.outputs.window.default_following); left to each design, it
    would move with the parameters, and the outputs would jump where it does (an overdamped secondary
    suspension starts its window a second later)."""
    return dataclasses.replace(sc.replaced(changes), window=sc.window)


class Model:
    """The parameters' scenario at a point p (:func:`scenario_at`: the start's window) and its outputs with their
    Jacobians, by runtime.sensitivity, each point once (``runs`` counts the sensitivity runs)."""

    def __init__(self, scenario, wrt, of):
        from runtime import scenario as scenario_module
        from runtime.studies.sensitivities import OUTPUTS, entry_counts, resolve
        from runtime.studies.sweep import scenario_key

        self.sc = scenario_module.load(scenario)
        params, self.outputs = resolve(self.sc, list(wrt), list(of))
        self.names = [p.name for p in params]
        self.nominal = np.array([p.value for p in params], dtype=float)
        self.keys = [scenario_key(name, self.sc) for name in self.names]
        counts = entry_counts(self.sc)
        self.sizes = [counts[OUTPUTS[name]] for name in self.outputs]
        self.runs, self._seen = 0, {}

    def at(self, p) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(values, Jacobians) at p: the outputs (size_k,) and d output / d p (size_k, n)."""
        p = np.asarray(p, dtype=float).ravel()
        key = p.tobytes()
        if key not in self._seen:
            from runtime.studies.sensitivities import sensitivity

            sc = scenario_at(self.sc, dict(zip(self.keys, map(float, p))))
            result = sensitivity(sc, self.names, self.outputs)
            self.runs += 1
            values, jacobians = [], []
            for name in self.outputs:
                value = result["value"][name]
                if any(v is None for v in value):
                    raise InputError(self.sc.source, [Problem(
                        f"of {name}", "has entries that the run does not define (" + "; ".join(
                            f"{k}: {why}" for k, why in result.get("notes", {}).get(name, {}).items()) + ")",
                        "choose outputs whose every entry is inside the run's window, or widen [output] window")])
                values.append(np.array(value, dtype=float))
                jacobians.append(np.array([result["gradient"][name][n] for n in self.names], dtype=float).T)
            self._seen[key] = values, jacobians
        return self._seen[key]


class SimulationFunction(ca.Callback):
    """p -> the outputs as a casadi.Function (a Callback), its Jacobian from the model (runtime.studies.design.Model, or
    optimize.SampleMean: anything with names, outputs, sizes, nominal and at(p)), or CasADi's finite differences."""

    def __init__(self, model: Model, name: str, finite_differences: bool):
        ca.Callback.__init__(self)
        self.model, self.finite_differences, self._jacobian = model, finite_differences, None
        # with finite differences the input is the relative change s, p = p0 + |p0| s (|p0| = 1 where p0 = 0), so
        # that CasADi's one absolute step is 1e-4 of every parameter
        self.scale = np.where(model.nominal != 0.0, np.abs(model.nominal), 1.0) if finite_differences else None
        opts = {"enable_fd": True, "fd_method": "central", "fd_options": {"h": 1e-4, "h_iter": False}} \
            if finite_differences else {}
        self.construct(name, opts)

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return len(self.model.outputs)

    def get_name_in(self, i):
        return "p"

    def get_name_out(self, i):
        return self.model.outputs[i]

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(len(self.model.names), 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.model.sizes[i], 1)

    def eval(self, arg):
        p = np.asarray(arg[0], dtype=float).ravel()
        values, _ = self.model.at(p if self.scale is None else self.model.nominal + self.scale * p)
        return [ca.DM(v) for v in values]

    def has_jacobian(self):
        return not self.finite_differences

    def get_jacobian(self, name, inames, onames, opts):
        self._jacobian = _Jacobian(self.model, name, inames, onames, opts)  # kept: CasADi holds no reference
        return self._jacobian


class _Jacobian(ca.Callback):
    """(p, the nominal outputs) -> d output_k / d p, each (size_k, n)."""

    def __init__(self, model: Model, name, inames, onames, opts):
        ca.Callback.__init__(self)
        self.model, self.inames, self.onames = model, list(inames), list(onames)
        self.construct(name, opts)

    def get_n_in(self):
        return 1 + len(self.model.outputs)

    def get_n_out(self):
        return len(self.model.outputs)

    def get_name_in(self, i):
        return self.inames[i]

    def get_name_out(self, i):
        return self.onames[i]

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(len(self.model.names), 1) if i == 0 else ca.Sparsity.dense(self.model.sizes[i - 1], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.model.sizes[i], len(self.model.names))

    def eval(self, arg):
        _, jacobians = self.model.at(arg[0])
        return [ca.DM(j) for j in jacobians]


def casadi_function(scenario, wrt, of, *, finite_differences: bool = False) -> ca.Function:
    """The simulation as a casadi.Function p -> (outputs ``of``) (module docstring); with ``finite_differences``,
    s -> (outputs) by CasADi's differences. ``scenario`` a path, TOML text, a dict or a Scenario; ``wrt`` and
    ``of`` as for runtime.sensitivity (bad names raise InputError). The Function's ``model`` attribute holds the
    nominal point (``model.nominal``) and the count of sensitivity runs (``model.runs``)."""
    model = Model(scenario, wrt, of)
    return SimulationFunction(model, "vtsgen_simulation_relative" if finite_differences else "vtsgen_simulation",
                    finite_differences)
