"""Checkpoints: pytrees saved as one uncompressed .npz, written atomically, checked on load.

A file is written to a temporary name in the same folder and renamed over the target, so
a run killed mid-write keeps its previous checkpoint. Loading checks the zip CRCs (every
array is read) and that every leaf of the expected tree is present with its shape and
dtype; any mismatch is a ValueError naming the file and the leaf.
"""

from __future__ import annotations

import contextlib
import json
import zipfile
from pathlib import Path

import jax
import numpy as np

from optdrive.runtime.files import atomic_write_text, write_synced

__all__ = ["CheckpointError", "atomic_write_text", "load", "read_meta", "save"]


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: corrupt, or of another configuration."""


def _keyed_leaves(tree) -> dict:
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {jax.tree_util.keystr(path): leaf for path, leaf in flat}


def save(path: Path, tree, meta: dict | None = None) -> None:
    """Write `tree` (and a JSON-able `meta` dict) to `path` (.npz) atomically."""
    arrays = {k: np.asarray(v) for k, v in _keyed_leaves(tree).items()}
    arrays["__meta__"] = np.frombuffer(json.dumps(meta or {}).encode(), np.uint8)
    write_synced(Path(path), lambda f: np.savez(f, **arrays))


@contextlib.contextmanager
def _open(path: Path):
    """The checkpoint at `path` as an open NpzFile with its meta dict: (z, meta). Any
    error reading it (in the with-block too) becomes a CheckpointError naming the file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "__meta__" not in z.files:
                raise CheckpointError(f"{path}: not a checkpoint (no meta)")
            yield z, json.loads(bytes(z["__meta__"]).decode())
    except CheckpointError:
        raise
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:  # JSONDecodeError too
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(e).__name__}: {e})") from None


def read_meta(path: Path) -> dict:
    """The meta dict of the checkpoint at `path` (reads no other array). Raises
    CheckpointError if the file is not a readable checkpoint."""
    with _open(Path(path)) as (_, meta):
        return meta


def load(path: Path, template):
    """(tree shaped like `template`, meta) from `path`; `template` may be abstract
    (jax.eval_shape). Raises CheckpointError (a ValueError) if the file is corrupt or
    does not match the template."""
    path = Path(path)
    expected = _keyed_leaves(template)
    with _open(path) as (z, meta):
        missing = [k for k in expected if k not in z.files]
        if missing:
            raise CheckpointError(
                f"{path}: not a checkpoint of this configuration (missing {missing[:3]})"
            )
        leaves = []
        for k, t in expected.items():
            a = z[k]  # reading the member checks its CRC
            if a.shape != tuple(t.shape) or a.dtype != np.dtype(t.dtype):
                raise CheckpointError(
                    f"{path}: leaf {k} is {a.dtype}{list(a.shape)}, expected "
                    f"{np.dtype(t.dtype)}{list(t.shape)} (a different configuration?)"
                )
            leaves.append(a)
    treedef = jax.tree_util.tree_structure(template)
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(a) for a in leaves]), meta
