"""A train: generated vehicle modules placed nose to tail, their matrices stacked block-diagonally.

The front end of vehicle 0 is at ``start`` at t = 0 and the train moves toward +x at speed V.
Vehicle k's front end stands the sum of the lengths of vehicles 0..k-1 behind it, its reference
(first car-body centre) ``FRONT`` behind its front end (half its length for a single car body),
and wheel w at x_w(t) = reference + wheel_offset_w + V t.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg


@dataclass(frozen=True, eq=False)
class Train:
    names: tuple[str, ...]  # vehicle name per car, front to back
    modules: tuple  # generated NumPy module per car
    parameters: tuple[np.ndarray, ...]  # parameter vector per car
    speed: float  # m/s
    dofs: tuple[str, ...]  # "<vehicle index>:<DOF name>"
    wheels: tuple[str, ...]  # "<vehicle index>:<wheel name>", front to back
    carbodies: tuple[str, ...]  # every car body, front to back: "<k>:<vehicle name>", or "<k>:<name>.<body>" of several
    carbody_dof: np.ndarray  # index in q of each car body's bounce
    carbody_pitch_dof: np.ndarray
    carbody_vehicle: np.ndarray  # vehicle index of each car body
    carbody_offset: np.ndarray  # m, each car body's centre from its vehicle's reference (first car-body centre)
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    Kc: np.ndarray  # (nq, W): generalized force per unit wheel displacement
    Cc: np.ndarray
    x0: np.ndarray  # (W,) wheel positions at t = 0
    wheel_mass: np.ndarray
    wheel_stiffness: np.ndarray  # primary, per wheel
    wheel_damping: np.ndarray
    static_load: np.ndarray  # (W,) N, wheel weight included

    def positions(self, t: float) -> np.ndarray:
        return self.x0 + self.speed * t


def assemble(names, modules, parameters, speed: float, start: float) -> Train:
    """Stack the vehicles; ``parameters[k]`` is the parameter vector of car k."""
    blocks = {k: [] for k in ("M", "C", "K", "Kc", "Cc")}
    wheel = {k: [] for k in ("x0", "m", "k1", "c1", "P")}
    dofs, wheels, bodies, carbody, pitch, owner, body_offset = [], [], [], [], [], [], []
    front, offset = start, 0
    for k, (mod, p) in enumerate(zip(modules, parameters)):
        for key, fn in (("M", mod.mass_matrix), ("C", mod.damping_matrix), ("K", mod.stiffness_matrix),
                        ("Kc", mod.wheel_stiffness_coupling), ("Cc", mod.wheel_damping_coupling)):
            blocks[key].append(np.asarray(fn(p), dtype=float))
        reference = front - mod.FRONT
        wheel["x0"].append(reference + np.asarray(mod.wheel_offsets(p), dtype=float))
        wheel["m"].append(mod.wheel_masses(p))
        wheel["k1"].append(mod.wheel_primary_stiffness(p))
        wheel["c1"].append(mod.wheel_primary_damping(p))
        wheel["P"].append(mod.static_wheel_loads(p))
        dofs += [f"{k}:{d}" for d in mod.DOFS]
        wheels += [f"{k}:{w}" for w in mod.WHEELS]
        bounces = [i for i, d in enumerate(mod.DOFS) if d.startswith("carbod") and d.endswith(".bounce")]
        for i in bounces:
            body = mod.DOFS[i][: -len(".bounce")]
            bodies.append(f"{k}:{mod.NAME}.{body}" if len(bounces) > 1 else f"{k}:{mod.NAME}")
            carbody.append(offset + i)
            pitch.append(offset + mod.DOFS.index(f"{body}.pitch"))
            owner.append(k)
            name = f"{body}.offset"  # the first car body is the reference: no offset parameter
            body_offset.append(float(p[mod.PARAMETERS.index(name)]) if name in mod.PARAMETERS else 0.0)
        offset += len(mod.DOFS)
        front -= mod.LENGTH
    cat = lambda key: np.concatenate([np.asarray(x, dtype=float).ravel() for x in wheel[key]])  # noqa: E731
    return Train(
        names=tuple(names), modules=tuple(modules), parameters=tuple(parameters), speed=float(speed),
        dofs=tuple(dofs), wheels=tuple(wheels), carbodies=tuple(bodies), carbody_dof=np.array(carbody),
        carbody_pitch_dof=np.array(pitch), carbody_vehicle=np.array(owner), carbody_offset=np.array(body_offset),
        M=scipy.linalg.block_diag(*blocks["M"]), C=scipy.linalg.block_diag(*blocks["C"]),
        K=scipy.linalg.block_diag(*blocks["K"]), Kc=scipy.linalg.block_diag(*blocks["Kc"]),
        Cc=scipy.linalg.block_diag(*blocks["Cc"]), x0=cat("x0"), wheel_mass=cat("m"), wheel_stiffness=cat("k1"),
        wheel_damping=cat("c1"), static_load=cat("P"))
