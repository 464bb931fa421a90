"""The on-disk cache of solved FE sections: $VTSGEN_CACHE/fe/<sha256>-<kind>.npz (default
~/.cache/vtsgen), keyed by a hash of the whole track definition, written atomically, read back or
recomputed when missing or unreadable. Each file holds its key and the definition it was solved for;
on reading, both and the arrays' shapes must be this track's, else it is solved again (a file copied
under another track's name, or a 20-mode file under a 40-mode key, is never used)."""

from __future__ import annotations

import os
import warnings
import zipfile
from pathlib import Path

import numpy as np

from modelgen.atomic import atomic_path, immediate

FORMAT = "vtsgen-fe-3"  # part of the hash: change it when the model or the stored arrays change


def cache_dir() -> Path:
    """Directory of the cache: $VTSGEN_CACHE, default ~/.cache/vtsgen."""
    return Path(os.environ.get("VTSGEN_CACHE") or Path.home() / ".cache" / "vtsgen")


def path(sha256: str, kind: str) -> Path:
    return cache_dir() / "fe" / f"{sha256}-{kind}.npz"


def cached(track, kind: str, compute, shapes: dict) -> dict:
    """The arrays stored for ``track`` (its ``sha256`` and ``definition``) and ``kind`` ("modes", "flexibility"),
    else ``compute()``d and stored. ``shapes``: name -> the array's shape, None where any length does."""
    file = path(track.sha256, kind)
    try:
        with np.load(file) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        arrays = None  # missing or unreadable: compute and overwrite
    if arrays is not None:
        wrong = _mismatch(arrays, track, shapes)
        if wrong is None:
            return {k: v for k, v in arrays.items() if not k.startswith("_")}
        warnings.warn(f"the FE cache file {file} {wrong}: solved again")
    arrays = compute()
    try:
        with immediate(), atomic_path(file) as tmp:  # a cache, not an output of the command: in place at once
            np.savez(tmp, _key=np.array(track.sha256), _definition=np.array(track.definition), **arrays)
    except OSError as exc:
        warnings.warn(f"FE cache not written ({exc}); the next run solves again")
    return arrays


def _mismatch(arrays: dict, track, shapes: dict) -> str | None:
    """Why stored arrays are not this track's, or None."""
    if str(arrays.get("_key", "")) != track.sha256 or str(arrays.get("_definition", "")) != track.definition:
        return "holds another track definition"
    for name, shape in shapes.items():
        got = arrays[name].shape if name in arrays else None
        if got is None or len(got) != len(shape) or any(s is not None and g != s for g, s in zip(got, shape)):
            return f"holds {name} of shape {got}, not {tuple('any' if s is None else s for s in shape)}"
    return None
