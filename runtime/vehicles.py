"""Vehicle modules for the runtime: a bundled or generated vehicle by name, or a topology file.

A name imports the committed module ``generated.<name>_<backend>``. A topology file is checked,
derived and generated on first use into a cache keyed by its content::

    $VTSGEN_CACHE (default ~/.cache/vtsgen) / <generator> / <topology sha256> / <name>_<backend>.py

where <generator> is the vtsgen version and a hash of the sources that shape the code (the
topology reader, the derivation, the emitter and the templates), so editing them never serves a
stale module.

Every generated module opens with the SHA-256 of its own content (modelgen/checksum.py), checked
before it is imported: a cached module that fails (edited, cut, emptied) is generated again, with a
one-line notice; a committed module of a bundled vehicle that fails, or that was made from another
topology of the bundled name, is replaced by the bundled topology's, generated into the cache, with a
notice; any other committed module that fails is bad input. Both backends are generated at once, so
a later use of either, in any process, imports the cached module and does no symbolic work (SymPy
is not even imported). Each file is written atomically and the text is deterministic.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import generated
from modelgen import topology, version
from modelgen.atomic import immediate
from modelgen.checksum import intact
from modelgen.errors import InputError, Problem

BACKENDS = ("numpy", "casadi")


def load(spec: str, base_dir: Path | None = None, backend: str = "numpy") -> ModuleType:
    """The generated module of ``spec``: a vehicle name, or a topology file path (relative to
    ``base_dir``, the scenario file's folder; default the working directory).

    Raises :class:`modelgen.errors.InputError` for an unknown name (listing the known ones), an
    unknown backend, or a bad topology file (every problem of it).
    """
    if backend not in BACKENDS:
        raise InputError(f"backend {backend!r}", [Problem("", "is not a backend", f"use one of {', '.join(BACKENDS)}")])
    if topology.NAME_PATTERN.match(spec):
        if spec in generated_names(backend):
            return _committed(spec, backend)
        if spec in topology.bundled():  # a bundled vehicle whose module is not committed yet
            return _from_file(topology.bundled()[spec], backend)
        known = sorted(set(topology.bundled()) | set().union(*(generated_names(b) for b in BACKENDS)))
        raise InputError(spec, [Problem("", "is not a bundled or generated vehicle",
                                        f"use one of {', '.join(known)}, or give the path of a topology file (*.toml)")])
    path = Path(spec)
    return _from_file(path if path.is_absolute() else Path(base_dir or Path.cwd()) / path, backend)


def generated_names(backend: str) -> set[str]:
    """Vehicles with a module for ``backend`` in the generated/ package."""
    suffix = f"_{backend}.py"
    return {p.name[: -len(suffix)] for p in Path(generated.__file__).parent.glob(f"*{suffix}")}


def cache_dir() -> Path:
    return Path(os.environ.get("VTSGEN_CACHE") or Path.home() / ".cache" / "vtsgen")


def notice(text: str) -> None:
    print(f"vtsgen: {text}", file=sys.stderr)


def _committed(name: str, backend: str) -> ModuleType:
    """A module of generated/, checked first (module docstring)."""
    file = Path(generated.__file__).parent / f"{name}_{backend}.py"
    data = file.read_bytes()
    bundled = topology.bundled().get(name)
    if bundled is not None:
        own = f"TOPOLOGY_SHA256 = {topology.load(bundled).sha256!r}".encode()
        if not (intact(data) and own in data):
            notice(f"{file} is not the module of the bundled {bundled.name} (edited, cut, or made from another "
                   f"file of that name); using one generated from {bundled} (restore it: vtsgen generate {name})")
            return _from_file(bundled, backend)
    elif not intact(data):
        raise InputError(str(file), [Problem("", "does not match its checksum (edited, cut or emptied)",
                                             "generate it again: vtsgen generate <its topology file>")])
    return _stamped(importlib.import_module(f"generated.{name}_{backend}"), data)


def _from_file(path: Path, backend: str) -> ModuleType:
    topo = topology.load(path)  # checks the file; no symbolic work
    folder = cache_dir() / generator_fingerprint() / topo.sha256
    file = folder / f"{topo.name}_{backend}.py"
    present = file.exists()
    own = f"TOPOLOGY_SHA256 = {topo.sha256!r}".encode()
    if not present or not (intact(data := file.read_bytes()) and own in data):
        from modelgen import derivation, emit

        if present:
            notice(f"the cached module {file} did not match its checksum or its key (edited, cut, or another "
                   "topology's): generated again")
        try:
            with immediate():  # a cache, not an output of the command: in place at once
                emit.write(folder, emit.generate(derivation.derive(topo)))
        except OSError as exc:
            raise InputError("VTSGEN_CACHE", [Problem("", f"cannot write the vehicle cache {folder} ({exc.strerror})",
                                                      "set VTSGEN_CACHE to a folder you can write to")]) from None
    return _stamped(_import(file, f"_vtsgen_cache_{topo.sha256[:16]}_{topo.name}_{backend}"), file.read_bytes())


def generator_fingerprint() -> str:
    """``<version>-<hash>`` of the sources that shape a generated module: modelgen's topology reader and
    its field checks, the derivation, the emitter and the templates (read as bytes, not imported)."""
    import hashlib

    root = Path(topology.__file__).parent
    digest = hashlib.sha256()
    sources = ["topology.py", "checks.py", "derivation.py", "emit.py", "checksum.py"]
    for source in [*(root / s for s in sources), *sorted((root / "templates").glob("*.j2"))]:
        digest.update(source.name.encode() + b"\0" + source.read_bytes())
    return f"{version()}-{digest.hexdigest()[:12]}"


def _stamped(module: ModuleType, data: bytes) -> ModuleType:
    """The module with MODULE_SHA256, the hash of the bytes it was imported from (set at its first import), which
    every result names (README, "What is checked")."""
    import hashlib

    if not hasattr(module, "MODULE_SHA256"):
        module.MODULE_SHA256 = hashlib.sha256(data).hexdigest()
    return module


def _import(file: Path, name: str) -> ModuleType:
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, file)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules[name] = module
    return sys.modules[name]


def check(c, where: str, module: ModuleType, p) -> None:
    """Report to ``c`` (at ``where``) what makes a parameter vector of a vehicle unusable: a wheel outside
    the vehicle or two at one position (the same rules as the topology file's), a stiffness or mass
    matrix that is not positive definite (a pitch with no stiffness) or not finite, static wheel loads
    that are not finite and positive (the vehicle would tip)."""
    import numpy as np

    offsets = np.asarray(module.wheel_offsets(p), dtype=float)
    rear, front = module.FRONT - module.LENGTH, module.FRONT
    outside = [f"{w} at {x:g} m" for w, x in zip(module.WHEELS, offsets) if not rear < x < front]
    if outside:
        c.add(where, f"puts wheels outside the vehicle ({rear:g} to {front:g} m from the first car-body centre): "
              + ", ".join(outside), "keep every wheelset between the vehicle's ends")
    if len(np.unique(np.round(offsets, 9))) < len(offsets):
        c.add(where, f"puts two wheelsets at one position ({', '.join(f'{x:g}' for x in offsets)} m)",
              "give each wheelset its own position")
    with np.errstate(all="ignore"):
        K = np.asarray(module.stiffness_matrix(p), dtype=float)
        M = np.asarray(module.mass_matrix(p), dtype=float)
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(M))):
            c.add(where, "gives matrices that are not finite (a value too large)", "give values of physical size")
            return
        try:
            np.linalg.cholesky(K)
            np.linalg.cholesky(M)
            loads = np.asarray(module.static_wheel_loads(p), dtype=float)
        except np.linalg.LinAlgError:
            c.add(where, "makes the vehicle's stiffness or mass matrix singular (a body with no support or no "
                  "stiffness in some direction)", "check the offsets (two wheelsets at a bogie centre give its "
                  "pitch no stiffness) and that masses, inertias and stiffnesses are positive")
            return
    if not (np.all(np.isfinite(loads)) and np.all(loads > 0)):
        c.add(where, f"gives static wheel loads that are not finite and positive ({loads})",
              "check the masses and offsets: every wheel must carry part of the weight")
