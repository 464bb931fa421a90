"""The structured Newmark step of :class:`runtime.step.coupling.StructuredStepper`, compiled (Numba).

Same algebra, same results to rounding: a chunk of steps runs in one compiled call, so the
Python overhead (about 45 us a NumPy step) is paid once per chunk. The step (``_step``) is written in
pieces that the tangent and the adjoint of the step (runtime/step/tangent.py) use as they are: ``_operator``
(the mode shapes at the wheels, the residual flexibility, the Gram matrices and the factors of the
W x W system at one time), ``_predict`` and ``_rhs`` (the Newmark right-hand side M mu + C cu in the
structured slots below), ``_products`` (the products of the modal vectors with the shapes at the wheels
that the right-hand side and the solve read) and ``_solve`` (S^-1 of right-hand sides), all for B
right-hand sides at once (the simulation's one, or the sensitivities' P tangent directions), with
``_rhs_T`` and ``_solve_T`` their transposes. For the simulation's one, the shapes and their products are
formed in the same loops (_shapes): each pass over the modes at a wheel forms the shapes' row and the
six products that read it. With Hertz contact, ``_step_hertz`` likewise.

A right-hand side of the compatibility step is given in four slots, (f_q, w, b_A, b_d): the vehicle
rows f_q, a wheel-force vector w that loads the modes by Phi w and the residual rows by R w, and
loads b_A and b_d of the modal and residual rows themselves, i.e. the vector
[f_q; b_A + Phi w; b_d + R w] of runtime.step.coupling.Coupling.dense.

Mode shapes and the residual flexibility are evaluated at the wheels only, inside the kernel, wheel-major
(Phi[w, n], each wheel's row a contiguous, vectorised loop over the modes):

- beam track: Phi_n(x0 + shift) = c (sin(k_n x0) cos(k_n shift) + cos(k_n x0) sin(k_n shift)), the wheels'
  sines and cosines of a run and a step's row of cos(k_n shift), sin(k_n shift); the residual
  R(x, xi) = T(x - xi) - T(x + xi) from the beam's table of T (runtime/tracks/beam.py);
- any track that gives its rail shapes as cubic Hermite interpolation between rail nodes
  (``rail_nodes``, ``rail_values``, ``rail_slopes``; the FE track), exactly as it interpolates them,
  and its residual as the Hermite form of ``rail_residual`` on the rail DOFs (w, theta per node), from the
  blocks between the wheels' elements held in the Work (_hold).

Products of four or more rows go to BLAS through ``np.dot``; keep BLAS single-threaded around a run
(threadpoolctl), which is faster at these sizes on this kind of machine.

Numba compiles all this on the first run of an install (then caches it on disk), and its cost grows with
the code that each compiled function links in, which LLVM optimises once more for every caller: so the
kernels write their results by loops into arrays they are given (no array expressions, no assignments
of arrays to slices, each of which brings a broadcasting loop nest or a formatted error), pass numbers
rather than literal flags where a flag would compile a version per value, and inline ``_step``.
"""

from __future__ import annotations

import contextlib
from collections import namedtuple
from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg
from numba.core import types
from numba.experimental import structref
from numba.np import numpy_support

from modelgen.errors import SimulationError
from runtime.step.compiling import ahead, alongside, drop_stale_builds, first_call
from runtime.step.contact import MAX_ITERATIONS, backward, cholesky, forward, solve_compression
from runtime.step.coupling import StructuredStepper, contact_tolerance

SINE, HERMITE = 0, 1
TINY = 1e-200  # flushed to zero (see _newmark_update)

class _FieldsType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


# the Numba types of the fields: C-contiguous float64 arrays of 1, 2, 3 dimensions, int64 and boolean ones
F1, F2, F3 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]
I1, I2, B1, B2 = types.int64[::1], types.int64[:, ::1], types.boolean[::1], types.boolean[:, ::1]


class _Fields(structref.StructRefProxy):
    """Named arrays handed to compiled code as one reference: a named tuple of arrays is handed over as each of
    its arrays, and each of them is reference-counted at every call of a compiled function that takes it, which
    for the run's dozens of arrays cost more than the small products of a step. ``fields`` declares each one's
    Numba type; a value is made that type (an array C-contiguous of its dtype, without a copy where it is one
    already), so that the type of the whole is known before any instance (numba_type: the signatures that a
    first run compiles ahead). Read from Python as attributes; compiled code reads and writes the same arrays."""

    fields: dict = {}

    def __new__(cls, **values):
        values = {name: _as_type(values[name], t, f"{cls.__name__}.{name}") for name, t in cls.fields.items()}
        instance = cls.construct(*values.values())
        instance._values = values
        return instance

    def __getattr__(self, name):
        try:
            return self.__dict__["_values"][name]
        except KeyError:
            raise AttributeError(name) from None

    @classmethod
    def numba_type(cls) -> types.StructRef:
        return cls._type_class(list(cls.fields.items()))


def _as_type(value, t, name: str):
    """``value`` as a value of Numba type t (an array type or a number type)."""
    if isinstance(t, types.Array):
        array = np.ascontiguousarray(value, dtype=numpy_support.as_dtype(t.dtype))
        if array.ndim != t.ndim:
            raise TypeError(f"{name}: {array.ndim} dimensions, not {t.ndim}")
        return array
    return numpy_support.as_dtype(t).type(value)


@structref.register
class _VehicleType(_FieldsType):
    pass


@structref.register
class _TrackType(_FieldsType):
    pass


@structref.register
class _WorkType(_FieldsType):
    pass


class Vehicle(_Fields):
    """The vehicle's constants of a run. Its matrices are block diagonal by car: ``dofs`` and ``wheels`` hold the
    offsets of each car's entries (runtime.step.compiled._offsets)."""

    fields = {**dict.fromkeys(("Sinv", "Z", "Zc", "Zk", "Gq", "X", "Xinv", "Xd", "X2", "Mu", "Mv", "Ma", "M", "C", "K",
                               "Kc", "Cc"), F2), **dict.fromkeys(("m", "c1", "k1", "Ps", "x0"), F1),
              "dofs": I1, "wheels": I1}


class Track(_Fields):
    """The track's constants of a run (TrackKernel; params[4] the spacing of the beam's Gram table), the beam's
    terms in x_i - x_j (``difference``: the residual's T, the Gram matrices' T_G, T_G', T_G''), the modal damping
    D, Lambda and 1 / Lambda, and ``flexibility``, what the Gram matrices G_k = (d^k Phi/dx^k)^T Lambda^-1 Phi are
    read from at the wheels (_grams): the beam's polynomials of T_G, T_G', T_G'' on the intervals of its table
    (runtime.tracks.beam.gram_table), a Hermite track's flexibility of the rail DOFs F = Phi_r Lambda^-1 Phi_r^T
    (Phi_r: the modes' deflections and slopes at the rail nodes)."""

    fields = {"kind": types.int64, "params": F1, "nodes": F1, "values": F2, "slopes": F2, "residual": F2,
              "difference": F3, "D": F1, "Lam": F1, "inv_lam": F1, "flexibility": F2}


class Work(_Fields):
    """Per-step arrays: the reference positions x0 of the points (the wheels, or probes) and their positions x = x0
    + shift of the step, the shapes and their x-derivatives there wheel-major (W, N) (Phi[w, n] = Phi_n(x_w)), the
    beam's c sin(k_n x0_w) and c cos(k_n x0_w) (W, N; empty for a Hermite track) and the rows cos(k_n shift),
    sin(k_n shift), k_n cos(k_n shift), k_n sin(k_n shift) and a scratch row of a step (``turns``), R, the W x W
    system (factors in place, or T with Hertz contact) and its pivots, each
    point's element and Hermite basis (values, first and second x-derivatives), the Gram matrices G_k =
    (d^k Phi/dx^k)^T Lambda^-1 Phi (k = 0, 1, 2), and on a Hermite track the blocks of the rail's flexibility and
    residual flexibility between the wheels' elements and the elements they are of (``near``, ``held``: _hold); on
    the beam the index of each wheel pair's sum x0_i + x0_j among the distinct ones (``pair_sum``), those sums
    (``sums``) and the table's terms at them (``sum_terms``: T_G, T_G', T_G'', T of the residual)."""

    fields = {"x0": F1, "x": F1, **dict.fromkeys(("Phi", "dPhi", "ddPhi", "d3Phi", "sines", "cosines", "turns"), F2),
              "R": F2, "system": F2, "pivots": I1, "element": I1, "basis": F2, "gram": F3,
              "near": types.float64[:, :, :, ::1], "held": I1, "pair_sum": I2, "sums": F1, "sum_terms": F2}


def _define_proxy(proxy, type_class) -> None:
    structref.define_proxy(proxy, type_class, list(proxy.fields))
    proxy._type_class = type_class


for _proxy, _type in ((Vehicle, _VehicleType), (Track, _TrackType), (Work, _WorkType)):
    _define_proxy(_proxy, _type)


@numba.njit(cache=True)
def _new_vehicle(*values):
    return Vehicle(*values)


@numba.njit(cache=True)
def _new_track(*values):
    return Track(*values)


@numba.njit(cache=True)
def _new_work(*values):
    return Work(*values)


Vehicle.construct, Track.construct, Work.construct = (staticmethod(f) for f in (_new_vehicle, _new_track, _new_work))
# ``symmetric``: the W x W system is taken in its symmetric form (_operator)
Step = namedtuple("Step", ["V", "e", "a0", "a1", "a2", "a3", "a4", "a5", "dt", "gamma", "correction", "symmetric"])


@dataclass(frozen=True)
class TrackKernel:
    """What the kernel needs of a track: its kind, two numbers (amplitude, length; period and spacing of the
    residual table), the rail nodes with the mode values and slopes there, and the residual data."""

    kind: int
    params: np.ndarray  # SINE: (amp, length, h, period); HERMITE: (0, length, 0, 0)
    nodes: np.ndarray
    values: np.ndarray
    slopes: np.ndarray
    residual: np.ndarray  # SINE: (2, table nodes) T and T'; HERMITE: (2 n_rail, 2 n_rail)


def track_kernel(track, correction: bool = True) -> TrackKernel | None:
    """The kernel's view of a track, or None when the kernel cannot evaluate it."""
    from runtime.tracks.beam import BeamTrack

    empty = np.zeros((1, 1))
    if isinstance(track, BeamTrack):
        amp = np.sqrt(2.0 / (track.mass_per_length * track.length))
        h, values, slopes = track.residual_table if correction else (1.0, np.zeros(2), np.zeros(2))
        return TrackKernel(SINE, np.array([amp, track.length, h, 2 * track.length]), np.zeros(1), empty, empty,
                           np.ascontiguousarray(np.stack([values, slopes])))
    if all(hasattr(type(track), k) for k in ("rail_nodes", "rail_values", "rail_slopes", "rail_residual")):
        residual = track.rail_residual if correction else np.zeros((1, 1))
        return TrackKernel(HERMITE, np.array([0.0, track.length, 0.0, 0.0]),
                           np.ascontiguousarray(track.rail_nodes, dtype=float),
                           np.ascontiguousarray(track.rail_values, dtype=float),
                           np.ascontiguousarray(track.rail_slopes, dtype=float),
                           np.ascontiguousarray(residual, dtype=float))
    return None


def run_constants(coupling, newmark, stepper: StructuredStepper) -> tuple[Vehicle, Track, Step]:
    """The constants of a run (Vehicle, Track, Step), from the factors of a StructuredStepper."""
    kernel = track_kernel(coupling.track, coupling.correction)
    if kernel is None:
        raise TypeError(f"no compiled shapes for {type(coupling.track).__name__}")
    tr, nm, V = coupling.train, newmark, coupling.train.speed
    a0, a1, a2, a3, a4, a5 = nm.coefficients
    hertz = coupling.contact is not None
    symmetric, Xinv = False, getattr(stepper, "Xinv", None)
    if not hertz and coupling.convective == 0.0 and not coupling.correction:
        try:  # X is the Schur complement of the vehicle's effective matrix on its wheels: positive definite
            Xinv = scipy.linalg.cho_solve(scipy.linalg.cho_factor(stepper.X), np.eye(coupling.W))
            symmetric = True
        except np.linalg.LinAlgError:
            pass
    # M (a0 u + a2 v + a3 a) + C (a1 u + a4 v + a5 a) = Mu u + Mv v + Ma a
    vehicle = Vehicle(
        Sinv=np.linalg.inv(tr.K + a0 * tr.M + a1 * tr.C), Z=stepper.Z, Zc=stepper.Zc, Zk=stepper.Zk,
        Gq=stepper.Gq, X=stepper.X, Xinv=Xinv if Xinv is not None else np.zeros_like(stepper.X),
        Xd=stepper.Xd, X2=np.diag(V * tr.wheel_damping + 2 * V * a1 * tr.wheel_mass) - V * stepper.H2,
        Mu=a0 * tr.M + a1 * tr.C, Mv=a2 * tr.M + a4 * tr.C, Ma=a3 * tr.M + a5 * tr.C, M=tr.M, C=tr.C,
        K=tr.K, Kc=tr.Kc, Cc=tr.Cc, m=tr.wheel_mass, c1=tr.wheel_damping, k1=tr.wheel_stiffness,
        Ps=tr.static_load, x0=tr.x0 - coupling.origin, dofs=_offsets(tr.dofs), wheels=_offsets(tr.wheels))
    # the beam's terms in x_i - x_j, constant as the wheels move together: the residual's T and the Gram
    # matrices' T_G^(k), k = 0, 1, 2 (runtime.tracks.beam.gram_table), these as their sums over the modes
    difference = np.zeros((4, coupling.W, coupling.W))
    if kernel.kind == SINE:
        from runtime.tracks.beam import gram_table, periodic_hermite

        distance = tr.x0[:, None] - tr.x0[None, :]
        if coupling.correction:
            difference[0] = periodic_hermite(distance, kernel.params[2], *kernel.residual, kernel.params[3])
        coefficients = kernel.params[0] ** 2 / (2 * stepper.Lam)  # sin a sin b = (cos(a - b) - cos(a + b)) / 2
        k = np.arange(1, stepper.Lam.size + 1) * np.pi / kernel.params[1]
        phase = distance[..., None] * k  # d/ds cos(k s) = -k sin(k s), d^2/ds^2 = -k^2 cos(k s)
        cosines, sines = np.cos(phase), np.sin(phase)
        difference[1], difference[2] = cosines @ coefficients, -(sines @ (coefficients * k))
        difference[3] = -(cosines @ (coefficients * k**2))
        spacing, flexibility = gram_table(kernel.params[1], coefficients)
    else:
        rail = np.empty((2 * kernel.nodes.size, stepper.Lam.size))  # rows w_0, theta_0, w_1, ...
        rail[0::2], rail[1::2] = kernel.values, kernel.slopes
        spacing, flexibility = 0.0, (rail / stepper.Lam) @ rail.T
    track = Track(kind=kernel.kind, params=np.append(kernel.params, spacing), nodes=kernel.nodes,
                  values=kernel.values, slopes=kernel.slopes, residual=kernel.residual, difference=difference,
                  D=stepper.D, Lam=stepper.Lam, inv_lam=1.0 / stepper.Lam, flexibility=flexibility)
    step = Step(float(V), float(coupling.convective), *map(float, nm.coefficients), float(nm.dt), float(nm.gamma),
                float(coupling.correction), float(symmetric))
    return vehicle, track, step


def work(track: Track, x0) -> Work:
    """The per-step arrays of the points at the reference positions x0 (track coordinates) on ``track``."""
    x0 = np.array(x0, dtype=float)
    N, W = track.Lam.size, x0.size
    sines = cosines = np.zeros((0, 0))
    near = np.zeros((2, 4 * W, 4, W) if track.kind == HERMITE else (2, 0, 4, 0))
    pair_sum, sums = np.zeros((0, 0), dtype=np.int64), np.zeros(0)
    if track.kind == SINE:  # k_n = n pi / L
        phase = x0[:, None] * (np.arange(1, N + 1) * np.pi / track.params[1])
        sines, cosines = track.params[0] * np.sin(phase), track.params[0] * np.cos(phase)  # times c
        i, j = np.triu_indices(W)  # the distinct sums x0_i + x0_j, and each pair's
        sums, index = np.unique(x0[i] + x0[j], return_inverse=True)
        pair_sum = np.zeros((W, W), dtype=np.int64)
        pair_sum[i, j] = pair_sum[j, i] = index
    arrays = {name: np.zeros((W, N)) for name in ("Phi", "dPhi", "ddPhi", "d3Phi")}
    return Work(x0=x0, x=x0.copy(), **arrays, sines=sines, cosines=cosines, turns=np.zeros((5, N)),
                R=np.zeros((W, W)), system=np.zeros((W, W)), pivots=np.zeros(W, dtype=np.int64),
                element=np.full(W, -1), basis=np.zeros((W, 12)), gram=np.zeros((3, W, W)), near=near,
                held=np.full(W, -2), pair_sum=pair_sum, sums=sums, sum_terms=np.zeros((4, sums.size)))


class CompiledStepper(StructuredStepper):
    """Runs chunks of steps in one compiled call; ``advance`` is the whole interface."""

    def __init__(self, coupling, newmark):
        super().__init__(coupling, newmark)
        self.vehicle, self.track, self.step_constants = run_constants(coupling, newmark, self)
        if coupling.contact is not None:
            self.hertz = np.array([coupling.contact.constant, contact_tolerance(coupling), MAX_ITERATIONS])
            self.static_compression = np.ascontiguousarray(coupling.static_compression, dtype=float)

    def at(self, origin: float) -> "CompiledStepper":
        """The same stepper on the track moved to line position ``origin``: the kernel's wheel positions are
        track coordinates, x0 - origin + V t."""
        moved = super().at(origin)
        moved.vehicle = Vehicle(**{**self.vehicle._values, "x0": self.coupling.train.x0 - origin})
        return moved

    def advance(self, i0: int, steps: int, u, v, a, every: int, rates: bool = False):
        """Steps i0+1 .. i0+steps; returns (u, v, a, records, failed) with the rows of the steps i % every == 0
        (with ``rates`` the modal velocities and accelerations too: runtime.step.coupling.Stepper.advance)."""
        c = self.coupling
        times = (i0 + 1 + np.arange(steps)) * self.newmark.dt
        x = c.train.x0[None, :] + c.train.speed * times[:, None]
        r, dr, ddr = (np.ascontiguousarray(p.reshape(x.shape)) for p in c.irregularity.profile(x.ravel()))
        rows = np.nonzero((i0 + 1 + np.arange(steps)) % every == 0)[0]
        out = {"u": np.empty((rows.size, c.size)), "acc": np.empty((rows.size, c.nq + c.N * rates)),
               "vel": np.empty((rows.size, c.N * rates)), "P": np.empty((rows.size, c.W)), "z": np.empty((rows.size, c.W))}
        u, v, a = u.copy(), v.copy(), a.copy()
        wk = work(self.track, self.vehicle.x0)
        hertz = c.contact is not None
        with first_call(*stepper_kernels(hertz)) as compiles:
            if compiles:
                compile_stepper(hertz)
            if hertz:
                out["delta"] = np.empty((rows.size, c.W))
                status = np.zeros(1, dtype=np.int64)
                failed = _advance_hertz(times, r, u, v, a, c.nq, self.vehicle, self.track, self.step_constants, wk,
                                        self.static_compression, self.hertz, rows, out["u"], out["acc"], out["vel"],
                                        out["P"], out["z"], out["delta"], status)
            else:
                tr, V = c.train, c.train.speed
                # the parts of the load that do not depend on the state: Kc r + V Cc r' and P_s - k1 r - V c1 r' - V^2 m r''
                load_q = np.ascontiguousarray(r @ tr.Kc.T + V * (dr @ tr.Cc.T))
                load_w = np.ascontiguousarray(tr.static_load - tr.wheel_stiffness * r - V * tr.wheel_damping * dr
                                              - V**2 * tr.wheel_mass * ddr)
                failed = _advance(times, r, load_q, load_w, u, v, a, c.nq, self.vehicle, self.track,
                                  self.step_constants, wk, rows, out["u"], out["acc"], out["vel"], out["P"], out["z"])
        if hertz and status[0] == 2:
            step = i0 + failed + 1
            raise SimulationError(f"the Hertz contact did not converge at step {step} (t = {step * self.newmark.dt:.6g} "
                                  "s); reduce dt")
        if failed >= 0:
            out = {key: value[rows < failed] for key, value in out.items()}
        return u, v, a, out, failed


STEP = numba.typeof(Step(*(0.0,) * len(Step._fields)))


def stepper_kernels(hertz: bool) -> tuple[tuple, str]:
    """The compiled function that CompiledStepper.advance calls, and what the notices call it (first_call)."""
    return ((_advance_hertz,), "the stepper with Hertz contact") if hertz else ((_advance,), "the stepper")


def compile_stepper(hertz: bool, ready=lambda: None) -> bool | None:
    """Compiles and caches the stepper that CompiledStepper.advance calls, for the signature it calls it with:
    its rows and slots C-contiguous float64 arrays, its counts int64, the types that _Fields declares. Without
    Hertz contact, on two cores: a second process compiles _operator (``kept`` the literal KEPT_PHI, as _step
    calls it), and caches it, while this one compiles _predict, _rhs, _solve, _newmark_update and _mode_sum, and then
    _advance itself, with _operator loaded from the cache once that process has ended
    (runtime.step.compiling.alongside). The halves take about as long; _advance's own compilation, last, stays
    serial: LLVM optimises and emits its whole call tree once more. ``ready()`` is called when what is left
    runs on one core (runtime.step.compiling.ahead). Returns whether the other process compiled _operator (None with
    Hertz contact or where it could not fork); where it did not, _advance compiled it here, on one core."""
    count, structs = types.int64, (Vehicle.numba_type(), Track.numba_type(), STEP, Work.numba_type())
    if hertz:
        ready()
        _advance_hertz.compile((F1, F2, F1, F1, F1, count) + structs + (F1, F1, I1) + (F2,) * 6 + (I1,))
        return None
    vehicle, track, step = structs[:3]
    operator_types = (types.float64,) + structs + (types.literal(KEPT_PHI), F3, F2, F3)
    with alongside(lambda: _operator.compile(operator_types)) as wait:
        _predict.compile((step, track) + (F2,) * 3 + (count, F3, F2))
        _rhs.compile((vehicle, step) + (F2,) * 3 + (count, F3, F2, F2))
        _solve.compile(structs + (F3,) + (F2,) * 8)
        _newmark_update.compile((F1,) * 4 + (count, STEP))
        _mode_sum.compile((F2, F1, count, F1))
        operator = wait()
    ready()
    _advance.compile((F1, F2, F2, F2, F1, F1, F1, count) + structs + (I1,) + (F2,) * 5)
    return operator


def compile_ahead(sc):
    """runtime.step.compiling.ahead for the stepper that a run of scenario ``sc`` will call, when that is a
    CompiledStepper (default_stepper; a following track's segments are models of the kind of sc.track): while
    the run's set-up goes on here, another process compiles it (compile_stepper)."""
    if track_kernel(sc.track, correction=False) is None:
        return contextlib.nullcontext()
    hertz = sc.contact is not None
    return ahead(*stepper_kernels(hertz), lambda ready: compile_stepper(hertz, ready))


def _offsets(names) -> np.ndarray:
    """Start of each car's entries in names "<car>:<name>" (in car order), and the total: (cars + 1,)."""
    cars = [int(n.split(":", 1)[0]) for n in names]
    return np.searchsorted(cars, np.arange(max(cars) + 2)).astype(np.int64)


# --- small linear algebra --------------------------------------------------------------------------

# Reassociation and fused multiply-adds only (no assumption about NaN or infinity), so that the
# reductions vectorise and a non-finite state still shows in the checks of the sweeps.
_FAST = {"reassoc", "contract"}


# Loops, not assignments of arrays to slices (out[:] = x + y): each such assignment brings Numba's setitem
# with its formatted shape errors (unicode joins and concatenations), seconds of the first compilation.

# Flags passed as numbers, not booleans: Numba compiles a function once per literal value of a flag
# argument, and once for all values of a number.
TRANSPOSED, AS_IS = 1.0, 0.0
# Which of the shapes' rows a step leaves in its Work (``kept``): Phi only (the derivatives' rows may be stale
# where their products were formed with them, the simulation), Phi' and Phi'' too, and Phi''' too (the tangents).
KEPT_PHI, KEPT_DERIVATIVES, KEPT_THIRD = 0, 1, 2


@numba.njit(cache=True, fastmath=_FAST)
def _block_dot(A, x, out, rows, cols, transpose, scale, beta):
    """out = scale A x + beta out (A^T x with ``transpose`` TRANSPOSED), beta 0 (out not read) or 1, for A block
    diagonal with blocks rows[k]:rows[k+1] x cols[k]:cols[k+1]."""
    add = beta != 0.0
    for k in range(rows.size - 1):
        if transpose != AS_IS:
            for j in range(cols[k], cols[k + 1]):
                t = 0.0
                for i in range(rows[k], rows[k + 1]):
                    t += A[i, j] * x[i]
                if add:
                    out[j] += scale * t
                else:
                    out[j] = scale * t
        else:
            for i in range(rows[k], rows[k + 1]):
                t = 0.0
                for j in range(cols[k], cols[k + 1]):
                    t += A[i, j] * x[j]
                if add:
                    out[i] += scale * t
                else:
                    out[i] = scale * t


@numba.njit(cache=True, fastmath=_FAST)
def _times(X, A, out, alpha, beta):
    """out = alpha X A + beta out for X (B, n) and A (n, m), beta 0 (out not read) or 1: BLAS's matrix-vector
    product row by row for B < 4 (it reads A once: a third of the time of loops that add each row of A into
    out), one matrix product for more (OpenBLAS's matrix product copies its operands into blocks first: for
    two or three rows that costs two to four times the products by rows). Loops rather than array
    expressions, which cost seconds to compile; beta a number, not a flag, so that Numba compiles one
    version, not one per literal value."""
    B, m, add = X.shape[0], A.shape[1], beta != 0.0
    if B >= 4:
        product = np.dot(np.ascontiguousarray(X), A)
        for b in range(B):
            for j in range(m):
                out[b, j] = out[b, j] + alpha * product[b, j] if add else alpha * product[b, j]
        return
    if not add and alpha == 1.0:  # straight into out: no temporary
        for b in range(B):
            np.dot(X[b], A, out[b])
        return
    row = np.empty(m)
    for b in range(B):
        np.dot(X[b], A, row)
        for j in range(m):
            out[b, j] = out[b, j] + alpha * row[j] if add else alpha * row[j]


@numba.njit(cache=True, fastmath=_FAST)
def _times_T(X, A, out, alpha, beta):
    """out = alpha X A^T + beta out for X (B, m) and A (n, m): as _times, the sums over A's contiguous rows."""
    B, n, m, add = X.shape[0], A.shape[0], A.shape[1], beta != 0.0
    if B >= 4:
        product = np.dot(np.ascontiguousarray(X), A.T)
        for b in range(B):
            for i in range(n):
                out[b, i] = out[b, i] + alpha * product[b, i] if add else alpha * product[b, i]
        return
    for b in range(B):
        for i in range(n):
            t = 0.0
            for j in range(m):
                t += A[i, j] * X[b, j]
            out[b, i] = out[b, i] + alpha * t if add else alpha * t


@numba.njit(cache=True, fastmath=_FAST)
def _rows_dot(A, X, rows, cols, transpose, out, alpha, beta):
    """out = alpha A x + beta out (A^T x with ``transpose`` TRANSPOSED) for each row x of X, beta 0 or 1 as in _times, A block
    diagonal as in _block_dot: by blocks for one or two rows; for more, by blocks on X^T, so that the innermost
    loop runs over the rows (vectorised; a block's own loops are a car's few DOFs): 0.6 times the time of one dense
    product at 10 rows, the reference train's blocks."""
    B = X.shape[0]
    if B <= 2:
        for b in range(B):
            _block_dot(A, X[b], out[b], rows, cols, transpose, alpha, beta)
        return
    n_in, n_out = X.shape[1], out.shape[1]
    XT, OT = np.empty((n_in, B)), np.zeros((n_out, B))
    for b in range(B):
        for j in range(n_in):
            XT[j, b] = X[b, j]
    for k in range(rows.size - 1):
        for i in range(rows[k], rows[k + 1]):
            for j in range(cols[k], cols[k + 1]):
                a = A[i, j]
                if transpose != AS_IS:
                    source, target = XT[i], OT[j]
                else:
                    source, target = XT[j], OT[i]
                for b in range(B):
                    target[b] += a * source[b]
    add = beta != 0.0
    for b in range(B):
        for i in range(n_out):
            out[b, i] = out[b, i] + alpha * OT[i, b] if add else alpha * OT[i, b]


@numba.njit(cache=True, fastmath=_FAST)
def _lu_factor(A, pivots):
    """A = P^T L U in place (partial pivoting, rows swapped whole; L unit lower below the diagonal). Each
    elimination updates whole rows, those entries left of the diagonal too (what they hold then is rounding
    residue): a loop of fixed length W vectorises without remainders, where the trailing rows' shrinking lengths
    left most of the work to scalar remainder loops (twice the time at W = 32). The multipliers are
    kept aside meanwhile and written below the diagonal at the end; the entries of U are computed as before."""
    n = A.shape[0]
    L = np.empty((n, n))  # the multipliers, below the diagonal (only those of the steps so far are read)
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(A[i, k]) > abs(A[p, k]):
                p = i
        pivots[k] = p
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            for j in range(k):
                L[k, j], L[p, j] = L[p, j], L[k, j]
        inv = 1.0 / A[k, k]
        top = A[k]
        for i in range(k + 1, n):
            f = A[i, k] * inv
            L[i, k] = f
            row = A[i]
            for j in range(n):
                row[j] -= f * top[j]
    for i in range(n):
        for j in range(i):
            A[i, j] = L[i, j]


@numba.njit(cache=True, fastmath=_FAST)
def _lu_solve(A, pivots, b):
    """x = A^-1 b from the factors of _lu_factor; b is overwritten and returned."""
    n = b.size
    for k in range(n):
        p = pivots[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        t = b[i]
        for j in range(i):
            t -= A[i, j] * b[j]
        b[i] = t
    for i in range(n - 1, -1, -1):
        t = b[i]
        for j in range(i + 1, n):
            t -= A[i, j] * b[j]
        b[i] = t / A[i, i]
    return b


@numba.njit(cache=True, fastmath=_FAST)
def _lu_solve_rows(A, pivots, X):
    """Each row x of X (B, n) overwritten by A^-1 x, from the factors of _lu_factor (_lu_solve for B right-hand
    sides at once, the inner loops over them)."""
    n, B = A.shape[0], X.shape[0]
    if B == 1:
        _lu_solve(A, pivots, X[0])
        return
    Y = np.empty((n, B))
    for b in range(B):
        for k in range(n):
            Y[k, b] = X[b, k]
    for k in range(n):
        p = pivots[k]
        if p != k:
            for b in range(B):
                Y[k, b], Y[p, b] = Y[p, b], Y[k, b]
    for i in range(n):  # two of the row's terms a pass over Y[i] (0.7 times the time of one)
        y, j = Y[i], 0
        while j + 1 < i:
            f, g, y0, y1 = A[i, j], A[i, j + 1], Y[j], Y[j + 1]
            for b in range(B):
                y[b] -= f * y0[b] + g * y1[b]
            j += 2
        if j < i:
            f, y0 = A[i, j], Y[j]
            for b in range(B):
                y[b] -= f * y0[b]
    for i in range(n - 1, -1, -1):
        y, j = Y[i], i + 1
        while j + 1 < n:
            f, g, y0, y1 = A[i, j], A[i, j + 1], Y[j], Y[j + 1]
            for b in range(B):
                y[b] -= f * y0[b] + g * y1[b]
            j += 2
        if j < n:
            f, y0 = A[i, j], Y[j]
            for b in range(B):
                y[b] -= f * y0[b]
        inv = 1.0 / A[i, i]
        for b in range(B):
            y[b] *= inv
    for b in range(B):
        for k in range(n):
            X[b, k] = Y[k, b]


@numba.njit(cache=True, fastmath=_FAST)
def _lu_solve_transposed(A, pivots, b):
    """x = A^-T b from the factors of _lu_factor (A^T = U^T L^T P); b is overwritten and returned."""
    n = b.size
    for i in range(n):
        t = b[i]
        for j in range(i):
            t -= A[j, i] * b[j]
        b[i] = t / A[i, i]
    for i in range(n - 1, -1, -1):
        t = b[i]
        for j in range(i + 1, n):
            t -= A[j, i] * b[j]
        b[i] = t
    for k in range(n - 1, -1, -1):
        p = pivots[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    return b


@numba.njit(cache=True, fastmath=_FAST)
def _lu_solve_rows_transposed(A, pivots, X):
    """Each row x of X (B, n) overwritten by A^-T x (_lu_solve_transposed for B right-hand sides at once, the
    inner loops over them, two of a row's terms a pass as in _lu_solve_rows). Its four substitution loops and
    _lu_solve_rows' are written out: one helper for them all, inlined or not, took 1.4-2 times as long (the
    loops over B no longer vectorised as well)."""
    n, B = A.shape[0], X.shape[0]
    if B == 1:
        _lu_solve_transposed(A, pivots, X[0])
        return
    Y = np.empty((n, B))
    for b in range(B):
        for k in range(n):
            Y[k, b] = X[b, k]
    for i in range(n):  # U^T
        y, j = Y[i], 0
        while j + 1 < i:
            f, g, y0, y1 = A[j, i], A[j + 1, i], Y[j], Y[j + 1]
            for b in range(B):
                y[b] -= f * y0[b] + g * y1[b]
            j += 2
        if j < i:
            f, y0 = A[j, i], Y[j]
            for b in range(B):
                y[b] -= f * y0[b]
        inv = 1.0 / A[i, i]
        for b in range(B):
            y[b] *= inv
    for i in range(n - 1, -1, -1):  # L^T
        y, j = Y[i], i + 1
        while j + 1 < n:
            f, g, y0, y1 = A[j, i], A[j + 1, i], Y[j], Y[j + 1]
            for b in range(B):
                y[b] -= f * y0[b] + g * y1[b]
            j += 2
        if j < n:
            f, y0 = A[j, i], Y[j]
            for b in range(B):
                y[b] -= f * y0[b]
    for k in range(n - 1, -1, -1):
        p = pivots[k]
        if p != k:
            for b in range(B):
                Y[k, b], Y[p, b] = Y[p, b], Y[k, b]
    for b in range(B):
        for k in range(n):
            X[b, k] = Y[k, b]


# --- the track at the wheels -------------------------------------------------------------------------

@numba.njit(cache=True, fastmath=_FAST)
def _shapes(shift, trk, derivatives, kept, wk, modal, b_A, at):
    """The shapes at the points x = x0 + shift (wk.x0; the positions into wk.x): Phi[w, n] = Phi_n(x_w), with
    ``derivatives`` Phi' and Phi'', with ``kept`` KEPT_THIRD the third x-derivative too; zero outside 0 <= x <=
    length. Each point's row is one contiguous loop over the modes (vectorised). Beam: c sin(k_n (x0_w + shift)) =
    S cos(k_n shift) + C sin(k_n shift) with S = c sin(k_n x0_w) and C = c cos(k_n x0_w) (wk.sines, wk.cosines) and
    the step's rows cos(k_n shift), sin(k_n shift) (wk.turns, by angle sums over n, eight modes apart so that the
    recurrence vectorises), Phi' = C k_n cos(k_n shift) - S k_n sin(k_n shift) from the step's rows of those
    products, Phi'' = -k_n^2 Phi. Hermite track: each point's element (-1 outside) and its basis (values on w_e,
    theta_e, w_e+1, theta_e+1, then their first and second x-derivatives) go to ``wk.element`` and ``wk.basis``,
    and the shapes are those combinations of the rail nodes' mode values and slopes.

    With one state's modal vectors (modal (3, 1, N): mu_A, cu_A; b_A (1, N)), c = Lambda^-1 b_A goes to modal[2]
    and the step's products at the wheels to ``at`` (_products), each summed in the loop that forms the row it
    reads, so that no row is read again; modal (3, 0, N): the shapes only. With ``kept`` KEPT_PHI the loop that
    forms the products writes Phi only, and on the beam forms Phi''^T c as Phi^T (-k_n^2 c): 4.5 against 6.5-7.5 us
    a step on the reference train for the loop that writes the three rows.

    Each combination of the flags has a loop of its own, free of branches: a flag tested inside a loop over the
    modes, even one the loop never changes, kept LLVM from vectorising it (twice the time of the loop)."""
    Phi, dPhi, ddPhi, d3Phi, element, basis, x, x0 = (wk.Phi, wk.dPhi, wk.ddPhi, wk.d3Phi, wk.element, wk.basis,
                                                      wk.x, wk.x0)
    W, N = Phi.shape
    length = trk.params[1]
    third = kept == KEPT_THIRD
    derivatives = derivatives or third
    for w in range(W):
        x[w] = x0[w] + shift
    fused, none = modal.shape[1] == 1, trk.inv_lam[:0]
    lean = fused and derivatives and kept == KEPT_PHI  # the derivatives' rows not written
    mu, cu, c = (modal[0, 0], modal[1, 0], modal[2, 0]) if fused else (none, none, none)
    if fused:
        for n in range(N):
            c[n] = trk.inv_lam[n] * b_A[0, n]
    if trk.kind == SINE:
        sines, cosines, turn_c, turn_s = wk.sines, wk.cosines, wk.turns[0], wk.turns[1]
        wave = np.pi / length  # k_n = n wave
        step = wave * shift
        c1, s1 = np.cos(step), np.sin(step)
        tc, ts = c1, s1
        for n in range(min(N, 8)):
            turn_c[n], turn_s[n] = tc, ts
            tc, ts = tc * c1 - ts * s1, ts * c1 + tc * s1
        c8, s8 = np.cos(8 * step), np.sin(8 * step)
        for n in range(8, N):  # the angle n + 1 = (n - 7) + 8, eight modes apart: vectorised
            turn_c[n] = turn_c[n - 8] * c8 - turn_s[n - 8] * s8
            turn_s[n] = turn_s[n - 8] * c8 + turn_c[n - 8] * s8
        kc, ks, kk = wk.turns[2], wk.turns[3], wk.turns[4]  # k_n cos(k_n shift), k_n sin(k_n shift), -k_n^2 (c)
        if derivatives:
            for n in range(N):
                k = (n + 1) * wave
                kc[n], ks[n], kk[n] = k * turn_c[n], k * turn_s[n], -k * k
            if lean:
                for n in range(N):
                    kk[n] *= c[n]
        for w in range(W):
            S, C, p, dp, ddp = sines[w], cosines[w], Phi[w], dPhi[w], ddPhi[w]
            if not 0.0 <= x[w] <= length:  # off the section: zero
                for n in range(N):
                    p[n], dp[n], ddp[n] = 0.0, 0.0, 0.0
                for r in range(6 if fused else 0):
                    at[r, 0, w] = 0.0
                continue
            t0 = t1 = t2 = t3 = t4 = t5 = 0.0
            if lean:
                for n in range(N):
                    pv, dv = S[n] * turn_c[n] + C[n] * turn_s[n], C[n] * kc[n] - S[n] * ks[n]
                    p[n] = pv
                    t0, t1, t3, t5 = t0 + pv * mu[n], t1 + pv * cu[n], t3 + pv * c[n], t5 + pv * kk[n]
                    t2, t4 = t2 + dv * cu[n], t4 + dv * c[n]
            elif derivatives and fused:
                for n in range(N):
                    pv, dv = S[n] * turn_c[n] + C[n] * turn_s[n], C[n] * kc[n] - S[n] * ks[n]
                    ddv = kk[n] * pv
                    p[n], dp[n], ddp[n] = pv, dv, ddv
                    t0, t1, t3 = t0 + pv * mu[n], t1 + pv * cu[n], t3 + pv * c[n]
                    t2, t4, t5 = t2 + dv * cu[n], t4 + dv * c[n], t5 + ddv * c[n]
            elif derivatives:
                for n in range(N):
                    pv = S[n] * turn_c[n] + C[n] * turn_s[n]
                    p[n], dp[n], ddp[n] = pv, C[n] * kc[n] - S[n] * ks[n], kk[n] * pv
            elif fused:
                for n in range(N):
                    pv = S[n] * turn_c[n] + C[n] * turn_s[n]
                    p[n] = pv
                    t0, t1, t3 = t0 + pv * mu[n], t1 + pv * cu[n], t3 + pv * c[n]
            else:
                for n in range(N):
                    p[n] = S[n] * turn_c[n] + C[n] * turn_s[n]
            if fused:
                at[0, 0, w], at[1, 0, w], at[2, 0, w], at[3, 0, w], at[4, 0, w], at[5, 0, w] = t0, t1, t2, t3, t4, t5
        if third:  # a pass of its own: in the loop over the wheels, even untaken, it took 1.5 x the time of the rest
            for w in range(W):
                dp, d3p = dPhi[w], d3Phi[w]
                for n in range(N):
                    d3p[n] = kk[n] * dp[n]
        return
    nodes, values, slopes = trk.nodes, trk.values, trk.slopes
    for w in range(W):
        p, dp, ddp, d3p = Phi[w], dPhi[w], ddPhi[w], d3Phi[w]
        if x[w] < 0.0 or x[w] > length:
            for n in range(N):
                p[n] = 0.0
                dp[n] = 0.0
                ddp[n] = 0.0
                d3p[n] = 0.0
            for j in range(12):
                basis[w, j] = 0.0
            element[w] = -1
            if fused:
                for r in range(6):
                    at[r, 0, w] = 0.0
            continue
        e, top = element[w], nodes.size - 2  # the element: nodes[e] <= x < nodes[e + 1], the last one closed:
        if e >= 0 and e < top and nodes[e + 1] <= x[w] < nodes[e + 2]:  # the point's last one or the next
            e += 1
        elif not (e >= 0 and nodes[e] <= x[w] and (x[w] < nodes[e + 1] or e == top)):  # else by bisection
            e = 0
            while e < top:
                mid = (e + top + 1) // 2
                if nodes[mid] <= x[w]:
                    e = mid
                else:
                    top = mid - 1
        h = nodes[e + 1] - nodes[e]
        t = (x[w] - nodes[e]) / h
        h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2
        d00, d10, d01, d11 = (6 * t**2 - 6 * t) / h, 3 * t**2 - 4 * t + 1, (-6 * t**2 + 6 * t) / h, 3 * t**2 - 2 * t
        e00, e10, e01, e11 = (12 * t - 6) / h**2, (6 * t - 4) / h, (-12 * t + 6) / h**2, (6 * t - 2) / h
        element[w] = e
        b = basis[w]
        b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7] = h00, h10 * h, h01, h11 * h, d00, d10, d01, d11
        b[8], b[9], b[10], b[11] = e00, e10, e01, e11
        a0, b0, a1, b1 = values[e], slopes[e], values[e + 1], slopes[e + 1]
        g10, g11 = h10 * h, h11 * h
        t0 = t1 = t2 = t3 = t4 = t5 = 0.0  # the four rows read once for the three shapes
        if lean:
            for n in range(N):
                pv = h00 * a0[n] + g10 * b0[n] + h01 * a1[n] + g11 * b1[n]
                dv = d00 * a0[n] + d10 * b0[n] + d01 * a1[n] + d11 * b1[n]
                ddv = e00 * a0[n] + e10 * b0[n] + e01 * a1[n] + e11 * b1[n]
                p[n] = pv
                t0, t1, t3 = t0 + pv * mu[n], t1 + pv * cu[n], t3 + pv * c[n]
                t2, t4, t5 = t2 + dv * cu[n], t4 + dv * c[n], t5 + ddv * c[n]
        elif derivatives and fused:
            for n in range(N):
                pv = h00 * a0[n] + g10 * b0[n] + h01 * a1[n] + g11 * b1[n]
                dv = d00 * a0[n] + d10 * b0[n] + d01 * a1[n] + d11 * b1[n]
                ddv = e00 * a0[n] + e10 * b0[n] + e01 * a1[n] + e11 * b1[n]
                p[n], dp[n], ddp[n] = pv, dv, ddv
                t0, t1, t3 = t0 + pv * mu[n], t1 + pv * cu[n], t3 + pv * c[n]
                t2, t4, t5 = t2 + dv * cu[n], t4 + dv * c[n], t5 + ddv * c[n]
        elif derivatives:
            for n in range(N):
                p[n] = h00 * a0[n] + g10 * b0[n] + h01 * a1[n] + g11 * b1[n]
                dp[n] = d00 * a0[n] + d10 * b0[n] + d01 * a1[n] + d11 * b1[n]
                ddp[n] = e00 * a0[n] + e10 * b0[n] + e01 * a1[n] + e11 * b1[n]
        elif fused:
            for n in range(N):
                pv = h00 * a0[n] + g10 * b0[n] + h01 * a1[n] + g11 * b1[n]
                p[n] = pv
                t0, t1, t3 = t0 + pv * mu[n], t1 + pv * cu[n], t3 + pv * c[n]
        else:
            for n in range(N):
                p[n] = h00 * a0[n] + g10 * b0[n] + h01 * a1[n] + g11 * b1[n]
        if fused:
            at[0, 0, w], at[1, 0, w], at[2, 0, w], at[3, 0, w], at[4, 0, w], at[5, 0, w] = t0, t1, t2, t3, t4, t5
    if third:  # a pass of its own, as on the beam
        for w in range(W):
            e, d3p = element[w], d3Phi[w]
            if e < 0:
                continue
            h = nodes[e + 1] - nodes[e]
            f0, f1, a0, b0, a1, b1 = 12 / h**3, 6 / h**2, values[e], slopes[e], values[e + 1], slopes[e + 1]
            for n in range(N):
                d3p[n] = f0 * (a0[n] - a1[n]) + f1 * (b0[n] + b1[n])


@numba.njit(cache=True)
def shapes_only(N, W):
    """The arguments (modal, b_A, at) of _shapes and _operator for the shapes without products."""
    return np.empty((3, 0, N)), np.empty((0, N)), np.empty((6, 0, W))


@numba.njit(cache=True, fastmath=_FAST)
def _products(wk, trk, modal, b_A, full, at):
    """The products of B states' modal vectors with the shapes at the wheels that a step's right-hand side and
    solve read (_rhs, _solve): c = Lambda^-1 b_A into modal[2] (modal (3, B, N): mu_A, cu_A, c), and at (6, B, W) =
    Phi^T mu_A, Phi^T cu_A, Phi'^T cu_A, Phi^T c, Phi'^T c, Phi''^T c (those with Phi' and Phi'' in the ``full``
    formulation), as three matrix products, one a shape, of it with the modal vectors that meet it (BLAS: 0.7
    times the time of six products of B rows, at B = 10). For one state, _shapes forms them with the shapes
    instead."""
    B, N = b_A.shape
    W = wk.Phi.shape[0]
    for b in range(B):
        for n in range(N):
            modal[2, b, n] = trk.inv_lam[n] * b_A[b, n]
    with_Phi = np.dot(wk.Phi, modal.reshape((3 * B, N)).T)  # (W, 3 B): mu_A, cu_A, c
    for b in range(B):
        for w in range(W):
            at[0, b, w], at[1, b, w], at[3, b, w] = with_Phi[w, b], with_Phi[w, B + b], with_Phi[w, 2 * B + b]
    if full:
        with_dPhi = np.dot(wk.dPhi, modal[1:].reshape((2 * B, N)).T)  # cu_A, c
        with_ddPhi = np.dot(wk.ddPhi, modal[2].T)  # c
        for b in range(B):
            for w in range(W):
                at[2, b, w], at[4, b, w], at[5, b, w] = with_dPhi[w, b], with_dPhi[w, B + b], with_ddPhi[w, b]


@numba.njit(cache=True, fastmath=_FAST)
def hermite_weights(t, h):
    """The weights of the cubic Hermite interpolant at offset t in [0, 1] of an interval of length h: with v, s a
    table's values and slopes at the interval's nodes k and k + 1, T = w0 v_k + w1 s_k + w2 v_k+1 + w3 s_k+1 and
    T' = w4 v_k + w5 s_k + w6 v_k+1 + w7 s_k+1 (the tuple w0..w7)."""
    t2 = t * t
    t3 = t2 * t
    return (2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * h, 3 * t2 - 2 * t3, (t3 - t2) * h,
            (6 * t2 - 6 * t) / h, 3 * t2 - 4 * t + 1, (6 * t - 6 * t2) / h, 3 * t2 - 2 * t)


@numba.njit(cache=True, fastmath=_FAST)
def hermite_table(s, h, values, slopes, derivative):
    """The cubic Hermite interpolant of a table on the nodes j h (value and slope per node) at s >= 0,
    or its derivative in s (``derivative``): runtime.tracks.beam.periodic_hermite for one point."""
    u = s / h
    k = min(int(u), values.size - 2)
    w = hermite_weights(u - k, h)
    if derivative:
        return w[4] * values[k] + w[5] * slopes[k] + w[6] * values[k + 1] + w[7] * slopes[k + 1]
    return w[0] * values[k] + w[1] * slopes[k] + w[2] * values[k + 1] + w[3] * slopes[k + 1]


@numba.njit(cache=True, fastmath=_FAST)
def _hold(trk, wk, correction):
    """Hermite track: wk.near[0] (and wk.near[1] with ``correction``) hold the 4 x 4 blocks of the rail DOFs'
    flexibility F (and residual flexibility) between the wheels' elements, near[m, 4 i + a, b, j] = M[p_i + a,
    p_j + b] (p_w = 2 element_w; zero for a wheel off the section), so that the Gram matrices and R are
    contiguous loops over the wheels (_near_forms). A wheel's rows and columns are copied when it enters an element
    (wk.held: the element each wheel's blocks are of), about every h / (V dt) steps a wheel."""
    element, held, near = wk.element, wk.held, wk.near
    W = element.size
    for i in range(W):
        if element[i] == held[i]:
            continue
        p = 2 * element[i]
        for m in range(2 if correction else 1):
            M = trk.flexibility if m == 0 else trk.residual
            for j in range(W):
                q = 2 * element[j]
                on = element[i] >= 0 and element[j] >= 0
                for a in range(4):
                    for b in range(4):
                        near[m, 4 * i + a, b, j] = M[p + a, q + b] if on else 0.0
                        near[m, 4 * j + b, a, i] = M[q + b, p + a] if on else 0.0
        held[i] = element[i]


@numba.njit(cache=True, fastmath=_FAST)
def _near_forms(near, basis, out, rows):
    """out[k][i, j] = h_i^(k)T M_ij h_j for k < rows, M_ij the block of wheels i, j in ``near`` (_hold, one of its
    two) and h_w^(k) the k-th x-derivative of wheel w's Hermite basis (basis[w, 4 k: 4 k + 4]): first s[r, j] =
    sum_b near[r, b, j] h_j[b] for every row r, then out[k][i, j] = sum_a h_i^(k)[a] s[4 i + a, j], each a loop
    over the wheels j."""
    W = basis.shape[0]
    s, h = np.empty((4 * W, W)), np.empty((4, W))
    for j in range(W):
        for b in range(4):
            h[b, j] = basis[j, b]
    h0, h1, h2, h3 = h[0], h[1], h[2], h[3]
    for r in range(4 * W):
        n0, n1, n2, n3, row = near[r, 0], near[r, 1], near[r, 2], near[r, 3], s[r]
        for j in range(W):
            row[j] = n0[j] * h0[j] + n1[j] * h1[j] + n2[j] * h2[j] + n3[j] * h3[j]
    for k in range(rows):
        G = out[k]
        for i in range(W):
            h0, h1, h2, h3 = basis[i, 4 * k], basis[i, 4 * k + 1], basis[i, 4 * k + 2], basis[i, 4 * k + 3]
            s0, s1, s2, s3, g = s[4 * i], s[4 * i + 1], s[4 * i + 2], s[4 * i + 3], G[i]
            for j in range(W):
                g[j] = h0 * s0[j] + h1 * s1[j] + h2 * s2[j] + h3 * s3[j]


@numba.njit(cache=True, fastmath=_FAST)
def _residual(shift, trk, wk):
    """wk.R[i, j] = R(x_i, x_j) at the wheels x = wk.x (their reference positions moved by ``shift``), zero for a
    wheel off the section. Beam: T(x_i - x_j) - T(x_i + x_j), the first term ``trk.difference`` (constant while the
    wheels move together), the second from the table of T (hermite_table, inlined) once for each distinct sum,
    wk.sums + 2 shift (_nodes); Hermite track: h_i^T G h_j, G the rail DOFs' residual flexibility and h_w the basis
    of wheel w (_near_forms)."""
    R, x = wk.R, wk.x
    W = x.size
    if trk.kind == SINE:
        length, h = trk.params[1], trk.params[2]
        values, slopes, terms = trk.residual[0], trk.residual[1], wk.sum_terms[3]
        nodes, t = _nodes(wk.sums, shift, h, values.size - 2)
        for p in range(nodes.size):
            k, u = nodes[p], t[p]
            u2 = u * u
            u3 = u2 * u
            terms[p] = ((2 * u3 - 3 * u2 + 1) * values[k] + (u3 - 2 * u2 + u) * h * slopes[k]
                        + (3 * u2 - 2 * u3) * values[k + 1] + (u3 - u2) * h * slopes[k + 1])
        D, pair_sum = trk.difference[0], wk.pair_sum
        for i in range(W):  # a row at a time (pair_sum is symmetric)
            on_i, index, row, d = 0.0 <= x[i] <= length, pair_sum[i], R[i], D[i]
            for j in range(W):
                row[j] = d[j] - terms[index[j]] if on_i and 0.0 <= x[j] <= length else 0.0
        return
    _near_forms(wk.near[1], wk.basis, R.reshape((1, W, W)), 1)

# --- the compatibility step ----------------------------------------------------------------------

@numba.njit(cache=True, fastmath=_FAST)
def _nodes(sums, shift, h, top):
    """The node k and the offset t in [0, 1] of each distinct wheel sum s = sums + 2 shift on a table of spacing h,
    s = (k + t) h (the last interval closed; k = 0 below, for sums of wheels off the section, which are not used):
    one loop over contiguous sums that vectorises, apart from the loops that read the table at the nodes."""
    nodes, offsets, inv_h = np.empty(sums.size, dtype=np.int64), np.empty(sums.size), 1.0 / h
    for p in range(sums.size):
        v = (sums[p] + 2.0 * shift) * inv_h
        k = max(0, min(int(v), top))
        nodes[p], offsets[p] = k, v - k
    return nodes, offsets


@numba.njit(cache=True, fastmath=_FAST)
def _grams(shift, trk, wk, derivatives):
    """The Gram matrices G_k[i, j] = sum_n Phi_n^(k)(x_i) Phi_n(x_j) / Lambda_n at the wheels x = wk.x (their
    reference positions moved by ``shift``), k = 0 (and 1, 2 with ``derivatives``), in O(W^2), not the O(W^2 N)
    of the sums; zero for a wheel off the section. Beam:
    with T_G the even function of trk.flexibility's polynomials (runtime.tracks.beam.gram_table), G_k = T_G^(k)(x_i
    - x_j) - T_G^(k)(x_i + x_j), the first term constant (trk.difference[1 + k]), the second read once for each
    distinct sum, wk.sums + 2 shift (the wheels move together): the nodes (_nodes) in a loop of its own, which
    vectorises, then T_G^(k) at each sum by Horner's rule in its interval's polynomial (1.6 times as fast as the
    quintic Hermite weights and the table's rows of T_G^(k)..T_G^(k+2) at the two nodes, the same polynomial),
    and G_k's rows, each k in loops of its own (no flag tested inside a loop: _shapes). Hermite track: G_k =
    h_i^(k)T F h_j, F the rail DOFs' flexibility and h_w^(k) the k-th x-derivative of wheel w's Hermite basis
    (_near_forms)."""
    W, x, table = wk.x.size, wk.x, trk.flexibility
    if trk.kind == SINE:
        length, h, difference = trk.params[1], trk.params[4], trk.difference
        terms, pair_sum = wk.sum_terms, wk.pair_sum
        nodes, t = _nodes(wk.sums, shift, h, table.shape[0] - 1)
        for d in range(3 if derivatives else 1):  # T^(d) by Horner's rule in t, its interval's six coefficients
            T, o = terms[d], 6 * d
            for p in range(nodes.size):
                c, u = table[nodes[p]], t[p]
                T[p] = c[o] + u * (c[o + 1] + u * (c[o + 2] + u * (c[o + 3] + u * (c[o + 4] + u * c[o + 5]))))
        for d in range(3 if derivatives else 1):
            G, T = wk.gram[d], terms[d]
            for i in range(W):  # a row at a time (pair_sum is symmetric)
                on_i, index, g, e = 0.0 <= x[i] <= length, pair_sum[i], G[i], difference[1 + d, i]
                for j in range(W):
                    g[j] = e[j] - T[index[j]] if on_i and 0.0 <= x[j] <= length else 0.0
        return
    _near_forms(wk.near[0], wk.basis, wk.gram, 3 if derivatives else 1)


@numba.njit(cache=True, fastmath=_FAST)
def _at_positions(shift, trk, s, wk, derivatives, kept, modal, b_A, at):
    """The track at the wheel positions x = wk.x0 + shift (into wk.x): the shapes (their x-derivatives with
    ``derivatives``, the rows ``kept``; with one state's modal vectors their products, _shapes), the
    residual R and the Gram matrices (_grams; G1, G2 with ``derivatives``)."""
    _shapes(shift, trk, derivatives, kept, wk, modal, b_A, at)
    if trk.kind == HERMITE:
        _hold(trk, wk, s.correction)
    if s.correction:
        _residual(shift, trk, wk)
    _grams(shift, trk, wk, derivatives)


@numba.njit(cache=True, fastmath=_FAST)
def _operator(shift, veh, trk, s, wk, kept, modal, b_A, at):
    """Everything the solve needs at the wheel positions x = wk.x0 + shift: the shapes (with their derivatives in
    the full formulation, the rows ``kept``: KEPT_PHI, ...; with one state's modal vectors, modal (3, 1, N) and b_A (1, N),
    the step's products at the wheels ``at`` too, _shapes; with modal (3, 0, N) none), R, the Gram matrices, and the
    LU factors of the W x W system
    M_z = I + Y Lambda^-1 Phi + Xd R, Y Lambda^-1 Phi = X G0 + X2 G1 + V^2 m G2, G_k = (d^k Phi/dx^k)^T Lambda^-1 Phi
    (runtime.step.coupling.StructuredStepper), a row at a time in one pass (X, X2, Xd block diagonal by car). In the
    paper's formulation without the correction (``s.symmetric``), M_z = X H with H = X^-1 + G0 symmetric positive
    definite: the Cholesky factor of H instead."""
    full = s.e != 0.0
    _at_positions(shift, trk, s, wk, full, kept, modal, b_A, at)
    W = wk.x.size
    system, wheels, G0, G1, G2 = wk.system, veh.wheels, wk.gram[0], wk.gram[1], wk.gram[2]
    if s.symmetric:
        for i in range(W):
            for j in range(W):
                system[i, j] = veh.Xinv[i, j] + G0[i, j]
        cholesky(system)
        return
    X, X2, Xd, R, m, VV = veh.X, veh.X2, veh.Xd, wk.R, veh.m, s.V * s.V
    f1, fd = 1.0 if full else 0.0, s.correction  # the terms' weights (G1, G2 and R are zero when not formed)
    for k in range(wheels.size - 1):  # X, X2, Xd block diagonal by car
        for i in range(wheels[k], wheels[k + 1]):
            row = system[i]
            g = VV * m[i] * f1
            for c in range(W):
                row[c] = g * G2[i, c]
            row[i] += 1.0
            for j in range(wheels[k], wheels[k + 1]):
                a, b, d = X[i, j], f1 * X2[i, j], fd * Xd[i, j]
                for c in range(W):
                    row[c] += a * G0[j, c] + b * G1[j, c] + d * R[j, c]
    _lu_factor(system, wk.pivots)


@numba.njit(cache=True, fastmath=_FAST)
def _predict(s, trk, u, v, a, nq, modal, b_A):
    """The Newmark predictors of the modes of B states u, v, a (B, size), mu_A = a0 u + a2 v + a3 a and cu_A = a1 u
    + a4 v + a5 a, into modal[0] and modal[1] (modal (3, B, N)), and the modal slot of the compatibility step's
    right-hand side, b_A = mu_A + D cu_A (B, N)."""
    B, N, D = u.shape[0], trk.Lam.size, trk.D
    for b in range(B):
        for n in range(N):
            un, vn, an = u[b, nq + n], v[b, nq + n], a[b, nq + n]
            mu, cu = s.a0 * un + s.a2 * vn + s.a3 * an, s.a1 * un + s.a4 * vn + s.a5 * an
            modal[0, b, n], modal[1, b, n] = mu, cu
            b_A[b, n] = mu + D[n] * cu


@numba.njit(cache=True, fastmath=_FAST)
def _rhs(veh, s, u, v, a, nq, at, f_q, w):
    """M mu + C cu of the compatibility step in the vehicle and wheel-force slots (f_q, w) (no loads; the modal
    slot is _predict's b_A, and b_d = 0), mu and cu the Newmark predictors (a0 u + a2 v + a3 a, a1 u + a4 v + a5 a)
    of q and A, with the products at the wheels ``at`` (_products):

        f_q = M mu_q + C cu_q - Cc Phi^T cu_A
        w = m Phi^T mu_A + c1 Phi^T cu_A - Cc^T cu_q (+ 2 V m Phi'^T cu_A in the full formulation)

    for B states at once: u, v, a (B, size), f_q (B, nq), w (B, W) (the primal B = 1, the tangent directions B = P)."""
    B, W, m, c1 = u.shape[0], w.shape[1], veh.m, veh.c1
    mu_q, cu_q = np.empty((B, nq)), np.empty((B, nq))
    for b in range(B):
        for k in range(nq):
            mu_q[b, k] = s.a0 * u[b, k] + s.a2 * v[b, k] + s.a3 * a[b, k]
            cu_q[b, k] = s.a1 * u[b, k] + s.a4 * v[b, k] + s.a5 * a[b, k]
    dofs, wheels = veh.dofs, veh.wheels
    _rows_dot(veh.M, mu_q, dofs, dofs, AS_IS, f_q, 1.0, 0.0)
    _rows_dot(veh.C, cu_q, dofs, dofs, AS_IS, f_q, 1.0, 1.0)
    _rows_dot(veh.Cc, at[1], dofs, wheels, AS_IS, f_q, -1.0, 1.0)
    _rows_dot(veh.Cc, cu_q, dofs, wheels, TRANSPOSED, w, -1.0, 0.0)
    V2 = 2.0 * s.V if s.e != 0.0 else 0.0  # (at[2] is not formed in the paper's formulation)
    for b in range(B):
        for j in range(W):
            w[b, j] += m[j] * at[0, b, j] + c1[j] * at[1, b, j] + (V2 * m[j] * at[2, b, j] if V2 != 0.0 else 0.0)


@numba.njit(cache=True, fastmath=_FAST)
def _solve(veh, trk, s, wk, at, c, f_q, w, b_d, q, A, d, force):
    """(q, A, d) = S^-1 [f_q; b_A + Phi w; b_d + R w] by StructuredStepper's elimination, for B right-hand
    sides at once (rows: f_q, q (B, nq), w, b_d, d, force (B, W), c, A (B, N)), from c = Lambda^-1 b_A and the
    products at the wheels ``at`` (_products: Phi^T c, Phi'^T c, Phi''^T c in at[3:6]). With the Gram matrices G_k
    of _operator (Phi^(k)T L_b = Phi^(k)T c + G_k P_k) and M_z = I + Y Lambda^-1 Phi + Xd R the factored W x W
    system, the wheel forces P = P_k - z are

        y = S_qq^-1 f_q,  P_k = w + Gq^T y,  M_z P = P_k - (X Phi^T c + X2 Phi'^T c + V^2 m Phi''^T c + Xd b_d)
        A = c + Lambda^-1 Phi P,  d = R P + b_d,  q = y + Z Phi^T A + e V Zc Phi'^T A + Zk d

    (written into ``force``: Lambda A = b_A + Phi P, the force that loads the modes). In the symmetric form
    (``s.symmetric``: M_z = X H, H = X^-1 + G0 by its Cholesky factor) the system is H P = X^-1 P_k - Phi^T c."""
    full = s.e != 0.0
    B, N, W = f_q.shape[0], c.shape[1], w.shape[1]
    dofs, wheels, inv_lam, m = veh.dofs, veh.wheels, trk.inv_lam, veh.m
    y, P_k, t_w = np.empty(f_q.shape), w.copy(), np.empty((B, W))
    Pc, P1c = at[3], at[4]
    _rows_dot(veh.Sinv, f_q, dofs, dofs, AS_IS, y, 1.0, 0.0)
    _rows_dot(veh.Gq, y, dofs, wheels, TRANSPOSED, P_k, 1.0, 1.0)
    if s.symmetric:
        _rows_dot(veh.Xinv, P_k, wheels, wheels, AS_IS, force, 1.0, 0.0)
        for b in range(B):  # H^-1 = L^-T L^-1 (runtime.step.contact, in place)
            for j in range(W):
                force[b, j] -= Pc[b, j]
            forward(wk.system, force[b], force[b])
            backward(wk.system, force[b], force[b])
    else:
        for b in range(B):
            for j in range(W):
                force[b, j] = P_k[b, j] - (s.V * s.V * m[j] * at[5, b, j] if full else 0.0)
        _rows_dot(veh.X, Pc, wheels, wheels, AS_IS, force, -1.0, 1.0)
        if full:
            _rows_dot(veh.X2, P1c, wheels, wheels, AS_IS, force, -1.0, 1.0)
        if s.correction:
            _rows_dot(veh.Xd, b_d, wheels, wheels, AS_IS, force, -1.0, 1.0)
        _lu_solve_rows(wk.system, wk.pivots, force)
    _times(force, wk.Phi, A, 1.0, 0.0)
    for b in range(B):
        for n in range(N):
            A[b, n] = c[b, n] + inv_lam[n] * A[b, n]
        for k in range(y.shape[1]):
            q[b, k] = y[b, k]
        for j in range(W):
            t_w[b, j] = Pc[b, j]
    _times_T(force, wk.gram[0], t_w, 1.0, 1.0)
    _rows_dot(veh.Z, t_w, dofs, wheels, AS_IS, q, 1.0, 1.0)
    if s.correction:
        for b in range(B):
            for j in range(W):
                d[b, j] = b_d[b, j]
        _times(force, wk.R, d, 1.0, 1.0)  # R symmetric
        _rows_dot(veh.Zk, d, dofs, wheels, AS_IS, q, 1.0, 1.0)
    else:
        d[:] = 0.0
    if full:
        for b in range(B):
            for j in range(W):
                t_w[b, j] = P1c[b, j]
        _times_T(force, wk.gram[1], t_w, 1.0, 1.0)
        _rows_dot(veh.Zc, t_w, dofs, wheels, AS_IS, q, s.e * s.V, 1.0)


@numba.njit(cache=True, fastmath=_FAST, inline="always")
def _step(shift, veh, trk, s, wk, u, v, a, nq, load_q, load_w, kept, new, P):
    """One compatibility step from the state (u, v, a) (1-d) to the wheel positions wk.x0 + shift: _predict,
    _operator (the shapes' rows ``kept`` in wk, and the products at the wheels with the shapes), _rhs
    with the state-free loads (f_q += Kc r + V Cc r', w += P_s - k1 r - V c1 r' - V^2 m r'') and _solve; the new
    [q; A; d] into ``new``, the wheel forces into P. Returns whether the solution is finite. Inlined into its
    callers (Numba IR): compiled on its own, its whole call tree would be optimised once more for it, seconds
    of the first compilation."""
    N, W, n = trk.Lam.size, wk.x0.size, u.size
    f_q, w, b_A, b_d = np.empty((1, nq)), np.empty((1, W)), np.empty((1, N)), np.zeros((1, W))
    q, A, d = np.empty((1, nq)), np.empty((1, N)), np.empty((1, W))
    modal, at = np.empty((3, 1, N)), np.empty((6, 1, W))
    u1, v1, a1 = u.reshape((1, n)), v.reshape((1, n)), a.reshape((1, n))
    _predict(s, trk, u1, v1, a1, nq, modal, b_A)
    _operator(shift, veh, trk, s, wk, kept, modal, b_A, at)
    _rhs(veh, s, u1, v1, a1, nq, at, f_q, w)
    for k in range(nq):
        f_q[0, k] += load_q[k]
    for j in range(W):
        w[0, j] += load_w[j]
    _solve(veh, trk, s, wk, at, modal[2], f_q, w, b_d, q, A, d, P.reshape((1, W)))
    total = 0.0  # a sum of finite numbers is finite unless it overflows
    for k in range(nq):
        new[k] = q[0, k]
        total += q[0, k]
    for k in range(N):
        new[nq + k] = A[0, k]
        total += A[0, k]
    for k in range(W):
        new[nq + N + k] = d[0, k]
    return np.isfinite(total)


@numba.njit(cache=True, fastmath=_FAST)
def _solve_T(veh, trk, s, wk, q_bar, A_bar, d_bar, f_bar, w_bar, bA_bar, bd_bar):
    """The transpose of the solve (c = Lambda^-1 b_A, its products, _solve) for K adjoints at once, one a row:
    (f_bar, bA_bar, bd_bar) = S^-T [q_bar; A_bar; d_bar], and w_bar = Phi^T bA_bar + R bd_bar (the adjoint of the
    wheel-force slot); q_bar, f_bar (K, nq), A_bar, bA_bar (K, N), d_bar, w_bar, bd_bar (K, W). _solve's lines in
    reverse order, the products with the shapes as products of the K rows with them (_times, _times_T), the
    adjoints that meet the same shape summed first:

        c_bar = A_bar + Phi (Z^T q_bar - X^T P_bar) + Phi' (e V Zc^T q_bar - X2^T P_bar) - Phi'' (V^2 m P_bar)

    (in the symmetric form Phi (Z^T q_bar - P_bar)), P_bar the adjoint of the wheel forces from M_z^T."""
    K, W = q_bar.shape[0], d_bar.shape[1]
    full = s.e != 0.0
    dofs, wheels = veh.dofs, veh.wheels
    at_bar, at1_bar, force_bar, t_w = np.empty((K, W)), np.empty((K, W)), np.empty((K, W)), np.empty((K, W))
    # q = y + Z (Phi^T c + G0 P) + Zk d + e V Zc (Phi'^T c + G1 P),  A = c + Lambda^-1 Phi P,  d = R P + b_d
    _rows_dot(veh.Z, q_bar, dofs, wheels, TRANSPOSED, at_bar, 1.0, 0.0)
    inv_lam = trk.inv_lam
    scaled = np.empty(A_bar.shape)  # Lambda^-1 A_bar
    for k in range(K):
        for n in range(inv_lam.size):
            scaled[k, n] = inv_lam[n] * A_bar[k, n]
    _times_T(scaled, wk.Phi, force_bar, 1.0, 0.0)
    _times(at_bar, wk.gram[0], force_bar, 1.0, 1.0)
    if s.correction:
        _rows_dot(veh.Zk, q_bar, dofs, wheels, TRANSPOSED, bd_bar, 1.0, 0.0)
        for k in range(K):
            for j in range(W):
                bd_bar[k, j] += d_bar[k, j]
        _times(bd_bar, wk.R, force_bar, 1.0, 1.0)  # R symmetric
    else:
        bd_bar[:] = 0.0
    if full:
        _rows_dot(veh.Zc, q_bar, dofs, wheels, TRANSPOSED, at1_bar, s.e * s.V, 0.0)
        _times(at1_bar, wk.gram[1], force_bar, 1.0, 1.0)
    if s.symmetric:  # H P = X^-1 P_k - Phi^T c
        for k in range(K):
            forward(wk.system, force_bar[k], force_bar[k])
            backward(wk.system, force_bar[k], force_bar[k])
        _rows_dot(veh.Xinv, force_bar, wheels, wheels, AS_IS, w_bar, 1.0, 0.0)  # P_k_bar
        for k in range(K):
            for j in range(W):
                at_bar[k, j] -= force_bar[k, j]
    else:  # M_z P = P_k - (X Phi^T c + X2 Phi'^T c + V^2 m Phi''^T c + Xd b_d)
        _lu_solve_rows_transposed(wk.system, wk.pivots, force_bar)
        for k in range(K):
            for j in range(W):
                w_bar[k, j] = force_bar[k, j]  # P_k_bar
        _rows_dot(veh.X, force_bar, wheels, wheels, TRANSPOSED, at_bar, -1.0, 1.0)
    for k in range(K):
        for n in range(A_bar.shape[1]):
            bA_bar[k, n] = A_bar[k, n]  # c_bar, made Lambda^-1 c_bar below
    _times(at_bar, wk.Phi, bA_bar, 1.0, 1.0)
    if full:
        _rows_dot(veh.X2, force_bar, wheels, wheels, TRANSPOSED, at1_bar, -1.0, 1.0)
        _times(at1_bar, wk.dPhi, bA_bar, 1.0, 1.0)
        for k in range(K):
            for j in range(W):
                t_w[k, j] = -s.V * s.V * veh.m[j] * force_bar[k, j]
        _times(t_w, wk.ddPhi, bA_bar, 1.0, 1.0)
    if s.correction:
        _rows_dot(veh.Xd, force_bar, wheels, wheels, TRANSPOSED, bd_bar, -1.0, 1.0)
    for k in range(K):  # c = Lambda^-1 b_A
        for n in range(inv_lam.size):
            bA_bar[k, n] *= inv_lam[n]
    y_bar = q_bar.copy()  # P_k = w + Gq^T y, y = S_qq^-1 f_q (S_qq symmetric)
    _rows_dot(veh.Gq, w_bar, dofs, wheels, AS_IS, y_bar, 1.0, 1.0)
    _rows_dot(veh.Sinv, y_bar, dofs, dofs, AS_IS, f_bar, 1.0, 0.0)


@numba.njit(cache=True, fastmath=_FAST)
def _rhs_T(veh, trk, s, wk, f_bar, w_bar, bA_bar, nq, lam):
    """The transpose of the right-hand side (_predict, _products' Phi^T mu_A, Phi^T cu_A, Phi'^T cu_A, _rhs) for
    K adjoints (rows of f_bar (K, nq), w_bar (K, W), bA_bar (K, N)), added to the q and A entries of lam[k] =
    (u_bar, v_bar, a_bar) (K, 3, size):

        mu_q = M f_bar,  cu_q = C f_bar - Cc w_bar,  mu_A = bA_bar + Phi (m w_bar),
        cu_A = D bA_bar + Phi (c1 w_bar - Cc^T f_bar) + 2 V Phi' (m w_bar) (the full formulation)"""
    K, N, W = f_bar.shape[0], bA_bar.shape[1], w_bar.shape[1]
    dofs, wheels, m, c1, D = veh.dofs, veh.wheels, veh.m, veh.c1, trk.D
    mu_q, cu_q = np.empty((K, nq)), np.empty((K, nq))
    _rows_dot(veh.M, f_bar, dofs, dofs, AS_IS, mu_q, 1.0, 0.0)
    _rows_dot(veh.C, f_bar, dofs, dofs, AS_IS, cu_q, 1.0, 0.0)
    _rows_dot(veh.Cc, w_bar, dofs, wheels, AS_IS, cu_q, -1.0, 1.0)
    t_w, m_w = np.empty((K, W)), np.empty((K, W))
    _rows_dot(veh.Cc, f_bar, dofs, wheels, TRANSPOSED, t_w, -1.0, 0.0)
    for k in range(K):
        for j in range(W):
            m_w[k, j] = m[j] * w_bar[k, j]
            t_w[k, j] += c1[j] * w_bar[k, j]
    mu_A, cu_A = bA_bar.copy(), np.empty((K, N))
    _times(m_w, wk.Phi, mu_A, 1.0, 1.0)
    for k in range(K):
        for n in range(N):
            cu_A[k, n] = D[n] * bA_bar[k, n]
    _times(t_w, wk.Phi, cu_A, 1.0, 1.0)
    if s.e != 0.0:
        _times(m_w, wk.dPhi, cu_A, 2.0 * s.V, 1.0)
    for b in range(K):
        u_bar, v_bar, a_bar = lam[b, 0], lam[b, 1], lam[b, 2]
        for k in range(nq):
            u_bar[k] += s.a0 * mu_q[b, k] + s.a1 * cu_q[b, k]
            v_bar[k] += s.a2 * mu_q[b, k] + s.a4 * cu_q[b, k]
            a_bar[k] += s.a3 * mu_q[b, k] + s.a5 * cu_q[b, k]
        for n in range(N):
            u_bar[nq + n] += s.a0 * mu_A[b, n] + s.a1 * cu_A[b, n]
            v_bar[nq + n] += s.a2 * mu_A[b, n] + s.a4 * cu_A[b, n]
            a_bar[nq + n] += s.a3 * mu_A[b, n] + s.a5 * cu_A[b, n]


@numba.njit(cache=True, fastmath=_FAST)
def _newmark_update(u, v, a, new, dynamic, s):
    """a_new = a0 (u_new - u) - a2 v - a3 a, v += dt ((1 - gamma) a + gamma a_new), u = u_new, for the first
    ``dynamic`` unknowns; the rest (d, or delta with Hertz contact) are algebraic: set, with zero rates.

    Values below TINY in magnitude are set to zero: a free vibration left behind by the train decays
    into subnormal numbers, whose arithmetic is many times slower, and nothing physical is that small."""
    for k in range(dynamic):
        acc = s.a0 * (new[k] - u[k]) - s.a2 * v[k] - s.a3 * a[k]
        vel = v[k] + s.dt * ((1.0 - s.gamma) * a[k] + s.gamma * acc)
        u[k] = new[k] if abs(new[k]) > TINY else 0.0
        v[k] = vel if abs(vel) > TINY else 0.0
        a[k] = acc if abs(acc) > TINY else 0.0
    for k in range(dynamic, u.size):
        u[k] = new[k]
        v[k] = 0.0
        a[k] = 0.0


@numba.njit(cache=True, fastmath=_FAST)
def _at_wheels(wk, u, v, a, nq, full, every, out):
    """The modal states at the wheels: out[k] for k = 0..8 = Phi^(i)T A (i = 0..3), Phi^(i)T A' (i = 0..2),
    Phi^(i)T A'' (i = 0..1), Phi^(i) the i-th x-derivative of the shapes (``every``); else those with Phi
    (0, 4, 7) and, with ``full`` (the full formulation), Phi'^T A, Phi'^T A', Phi''^T A (1, 5, 2). One pass
    over each wheel's rows, all its sums at once (nine products by BLAS read the rows nine times: 2-3 times
    as long)."""
    W, N = wk.Phi.shape
    A, dA, ddA = u[nq:nq + N], v[nq:nq + N], a[nq:nq + N]
    for w in range(W):
        p, dp, ddp, d3p = wk.Phi[w], wk.dPhi[w], wk.ddPhi[w], wk.d3Phi[w]
        t0 = t1 = t2 = t3 = t4 = t5 = t6 = t7 = t8 = 0.0
        if every:  # each combination of the flags a loop of its own (_shapes)
            for n in range(N):
                t0, t4, t7 = t0 + p[n] * A[n], t4 + p[n] * dA[n], t7 + p[n] * ddA[n]
                t1, t5, t8 = t1 + dp[n] * A[n], t5 + dp[n] * dA[n], t8 + dp[n] * ddA[n]
                t2, t6, t3 = t2 + ddp[n] * A[n], t6 + ddp[n] * dA[n], t3 + d3p[n] * A[n]
            out[3, w], out[6, w], out[8, w] = t3, t6, t8
        elif full:
            for n in range(N):
                t0, t4, t7 = t0 + p[n] * A[n], t4 + p[n] * dA[n], t7 + p[n] * ddA[n]
                t1, t5, t2 = t1 + dp[n] * A[n], t5 + dp[n] * dA[n], t2 + ddp[n] * A[n]
        else:
            for n in range(N):
                t0, t4, t7 = t0 + p[n] * A[n], t4 + p[n] * dA[n], t7 + p[n] * ddA[n]
        out[0, w], out[4, w], out[7, w] = t0, t4, t7
        if every or full:
            out[1, w], out[5, w], out[2, w] = t1, t5, t2


@numba.njit(cache=True, fastmath=_FAST)
def _mode_sum(Phi, x, offset, out):
    """out[w] = sum_n Phi[w, n] x[offset + n] for Phi (W, N): BLAS's matrix-vector product."""
    np.dot(Phi, x[offset:offset + Phi.shape[1]], out)


@numba.njit(cache=True, fastmath=_FAST)
def _wheels(veh, s, u, v, nq, at, r, dr, ddr, static, z, zd, zdd, P):
    """The wheels by compatibility at a state: z = Phi^T A + d + r, z' and z'' (runtime.step.coupling.Coupling.wheels),
    and their force P = P_s + Kc^T q + Cc^T q' - k1 z - c1 z' - m z'' (P_s = ``static``: zero for a tangent), from
    the modal states at the wheels ``at`` (_at_wheels)."""
    W, V, full, d = z.size, s.V, s.e != 0.0, u.size - z.size
    for j in range(W):
        z[j] = at[0, j] + u[d + j] + r[j]
        zd[j] = at[4, j] + V * dr[j]
        zdd[j] = at[7, j] + V * V * ddr[j]
        if full:
            zd[j] += V * at[1, j]
            zdd[j] += 2.0 * V * at[5, j] + V * V * at[2, j]
    n, P_row = u.size, P.reshape((1, W))  # the blocks read u[:nq], v[:nq] only
    _rows_dot(veh.Kc, u.reshape((1, n)), veh.dofs, veh.wheels, TRANSPOSED, P_row, 1.0, 0.0)
    _rows_dot(veh.Cc, v.reshape((1, n)), veh.dofs, veh.wheels, TRANSPOSED, P_row, 1.0, 1.0)
    for j in range(W):
        P[j] += static[j] - veh.k1[j] * z[j] - veh.c1[j] * zd[j] - veh.m[j] * zdd[j]


@numba.njit(cache=True, nogil=True)
def _advance(times, r, load_q, load_w, u, v, a, nq, veh, trk, s, wk, rows, out_u, out_acc, out_vel, out_P, out_z):
    """The steps of StructuredStepper.step, in place on u, v, a: per step _step and the Newmark update. Records
    the steps ``rows`` (the accelerations of the first out_acc.shape[1] unknowns, the velocities of the first
    out_vel.shape[1] modes, the wheel forces of the step's solve and the wheels z = Phi^T A + d + r); returns
    the index of the first step whose state is not finite, -1 for none."""
    N, W = trk.Lam.size, veh.x0.size
    new, z, P = np.empty(u.size), np.empty(W), np.empty(W)
    row = 0
    for i in range(times.size):
        if not _step(s.V * times[i], veh, trk, s, wk, u, v, a, nq, load_q[i], load_w[i], KEPT_PHI, new, P):
            return i
        _newmark_update(u, v, a, new, nq + N, s)
        if row < rows.size and rows[row] == i:
            _mode_sum(wk.Phi, u, nq, z)
            for j in range(W):
                z[j] += u[nq + N + j] + r[i, j]
            _record(row, u, v, a, nq, P, z, out_u, out_acc, out_vel, out_P, out_z)
            row += 1
    return -1


@numba.njit(cache=True, inline="always")
def _record(row, u, v, a, nq, P, z, out_u, out_acc, out_vel, out_P, out_z):
    """Row ``row`` of a run's records: the state u, the first out_acc.shape[1] accelerations, the velocities
    of the first out_vel.shape[1] modes, the wheel forces P and the wheels z (inlined into the steppers)."""
    for k in range(u.size):
        out_u[row, k] = u[k]
    for k in range(out_acc.shape[1]):
        out_acc[row, k] = a[k]
    for k in range(out_vel.shape[1]):
        out_vel[row, k] = v[nq + k]
    for j in range(P.size):
        out_P[row, j] = P[j]
        out_z[row, j] = z[j]


# --- the step with Hertz contact -------------------------------------------------------------------

@numba.njit(cache=True, fastmath=_FAST)
def _operator_hertz(shift, veh, trk, s, wk, third):
    """The shapes at wk.x0 + shift (derivatives with ``third``), R, the Gram matrices and, in wk.system, the flexibility the
    wheels and the rail show to the contact forces in a step, T = X^-1 + Phi^T Lambda^-1 Phi + R."""
    _at_positions(shift, trk, s, wk, third, KEPT_THIRD if third else KEPT_PHI,
                  *shapes_only(trk.Lam.size, wk.x0.size))
    T, Xinv, G0, R = wk.system, veh.Xinv, wk.gram[0], wk.R
    for i in range(T.shape[0]):  # loops, not assignments of arrays to slices (compiled.py's note)
        for j in range(T.shape[1]):
            T[i, j] = Xinv[i, j] + G0[i, j] + (R[i, j] if s.correction else 0.0)


@numba.njit(cache=True, fastmath=_FAST)
def _rhs_hertz(veh, trk, s, u, v, a, nq, f_q, f_z, b_A):
    """M mu + C cu with the wheels as DOFs, u = [q; A; z; delta] (runtime.step.coupling, Hertz):

        f_q = M mu_q + C cu_q - Cc cu_z,  f_z = m mu_z + c1 cu_z - Cc^T cu_q,  b_A = mu_A + D cu_A"""
    N, W, D, m, c1 = trk.Lam.size, f_z.size, trk.D, veh.m, veh.c1
    for n in range(N):
        j = nq + n
        b_A[n] = s.a0 * u[j] + s.a2 * v[j] + s.a3 * a[j] + D[n] * (s.a1 * u[j] + s.a4 * v[j] + s.a5 * a[j])
    cu_q, cu_z, t_q = np.empty(nq), np.empty(W), np.empty(nq)
    for k in range(nq):
        cu_q[k] = s.a1 * u[k] + s.a4 * v[k] + s.a5 * a[k]
    for w in range(W):
        j = nq + N + w
        cu_z[w] = s.a1 * u[j] + s.a4 * v[j] + s.a5 * a[j]
        f_z[w] = m[w] * (s.a0 * u[j] + s.a2 * v[j] + s.a3 * a[j]) + c1[w] * cu_z[w]
    _block_dot(veh.Mu, u, f_q, veh.dofs, veh.dofs, AS_IS, 1.0, 0.0)
    _block_dot(veh.Mv, v, t_q, veh.dofs, veh.dofs, AS_IS, 1.0, 0.0)
    f_q += t_q
    _block_dot(veh.Ma, a, t_q, veh.dofs, veh.dofs, AS_IS, 1.0, 0.0)
    f_q += t_q
    _block_dot(veh.Cc, cu_z, t_q, veh.dofs, veh.wheels, AS_IS, 1.0, 0.0)
    f_q -= t_q
    t_w = np.empty(W)
    _block_dot(veh.Cc, cu_q, t_w, veh.dofs, veh.wheels, TRANSPOSED, 1.0, 0.0)
    f_z -= t_w


@numba.njit(cache=True, fastmath=_FAST)
def _eliminate_hertz(veh, trk, wk, f_q, f_z, b_A, y, z_k, L_b):
    """The parts of the Hertz step before the contact: y = S_qq^-1 f_q, z_k = X^-1 (f_z + Gq^T y),
    L_b = Lambda^-1 b_A; returns Phi^T L_b."""
    W = f_z.size
    _block_dot(veh.Sinv, f_q, y, veh.dofs, veh.dofs, AS_IS, 1.0, 0.0)
    t_w = np.empty(W)
    _block_dot(veh.Gq, y, t_w, veh.dofs, veh.wheels, TRANSPOSED, 1.0, 0.0)
    _block_dot(veh.Xinv, f_z + t_w, z_k, veh.wheels, veh.wheels, AS_IS, 1.0, 0.0)
    inv_lam = trk.inv_lam
    for n in range(b_A.size):
        L_b[n] = b_A[n] * inv_lam[n]
    return np.dot(wk.Phi, L_b)


@numba.njit(cache=True, fastmath=_FAST)
def _finish_hertz(veh, trk, wk, y, z_k, L_b, P, q, A, z):
    """The rest of the Hertz step once the contact forces P are known: A = L_b + Lambda^-1 Phi P,
    z = z_k - X^-1 P, q = y + Z z."""
    np.dot(P, wk.Phi, A)
    inv_lam = trk.inv_lam
    for n in range(A.size):
        A[n] = L_b[n] + inv_lam[n] * A[n]
    t_w = np.empty(P.size)
    _block_dot(veh.Xinv, P, t_w, veh.wheels, veh.wheels, AS_IS, 1.0, 0.0)
    for w in range(z.size):
        z[w] = z_k[w] - t_w[w]
    _block_dot(veh.Z, z, q, veh.dofs, veh.wheels, AS_IS, 1.0, 0.0)
    q += y


@numba.njit(cache=True, fastmath=_FAST)
def _step_hertz(shift, r, u, v, a, nq, veh, trk, s, wk, delta_s, hertz, third, P, new):
    """One step of StructuredStepper._hertz_step (see there for the equations) from (u, v, a): _operator_hertz
    at the wheel positions wk.x0 + shift (the shapes' derivatives with ``third``), _rhs_hertz with the static loads,
    _eliminate_hertz, the contact solve delta + T P(delta) = c, c = delta_s + z_k - Phi^T L_b - r
    (runtime.step.contact.solve_compression), and _finish_hertz: the contact forces into P and the new
    [q; A; z; delta] into ``new``. Returns 0, 1 when the state became non-finite, 2 when the contact
    iterations did not converge."""
    G, tolerance, iterations = hertz[0], hertz[1], int(hertz[2])
    W, N = veh.x0.size, trk.Lam.size
    n = nq + N + W
    f_q, f_z, b_A, y, z_k, L_b = np.empty(nq), np.empty(W), np.empty(N), np.empty(nq), np.empty(W), np.empty(N)
    _operator_hertz(shift, veh, trk, s, wk, third)
    _rhs_hertz(veh, trk, s, u, v, a, nq, f_q, f_z, b_A)
    f_z += veh.Ps
    at_wheels = _eliminate_hertz(veh, trk, wk, f_q, f_z, b_A, y, z_k, L_b)
    delta = u[n:].copy()
    if solve_compression(wk.system, delta_s + z_k - at_wheels - r, G, delta, tolerance, iterations) < 0:
        return 2
    k = 2.0 / G**1.5
    for w in range(W):
        P[w] = k * delta[w] ** 1.5 if delta[w] > 0.0 else 0.0
    _finish_hertz(veh, trk, wk, y, z_k, L_b, P, new[:nq], new[nq:nq + N], new[nq + N:n])
    if not np.isfinite(np.sum(new[:n])):
        return 1
    for w in range(W):
        new[n + w] = delta[w]
    return 0


@numba.njit(cache=True, nogil=True)
def _advance_hertz(times, r, u, v, a, nq, veh, trk, s, wk, delta_s, hertz, rows, out_u, out_acc, out_vel, out_P,
                   out_z, out_delta, status):
    """The steps of StructuredStepper._hertz_step (_step_hertz), in place on u, v, a. Returns the index of the
    first step that failed, -1 for none; status[0] is then 1 when the state became non-finite and 2 when
    the contact iterations did not converge."""
    W, N = veh.x0.size, trk.Lam.size
    n = nq + N + W
    P, new = np.empty(W), np.empty(u.size)
    row = 0
    for i in range(times.size):
        failed = _step_hertz(s.V * times[i], r[i], u, v, a, nq, veh, trk, s, wk, delta_s, hertz, False, P, new)
        if failed:
            status[0] = failed
            return i
        _newmark_update(u, v, a, new, n, s)
        if row < rows.size and rows[row] == i:
            _record(row, u, v, a, nq, P, u[nq + N:n], out_u, out_acc, out_vel, out_P, out_z)
            for w in range(W):
                out_delta[row, w] = u[n + w]
            row += 1
    return -1


with contextlib.suppress(AttributeError):  # the cached builds of all three kernel modules match their sources
    drop_stale_builds(_advance._cache._cache_path)  # (another Numba without this attribute: its cache as it is)
