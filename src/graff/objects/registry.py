"""One name space for every object: built-ins, ContactDB objects, exported folders, meshes.

Object specs accepted by :func:`resolve_object` (and so by every ``graff`` command):

* a built-in category, ``"mug"``, optionally with a seed, ``"mug-3"``;
* ``"contactdb:NAME"``, a ContactDB object (see :mod:`graff.objects.contactdb`);
* the path of an exported object folder (written by :meth:`ObjectAsset.save`);
* the path of a mesh file (``.obj``, ``.stl``, ``.ply``, ``.glb``), imported as a novel object.

Names are tried before paths: a folder called ``mug`` is reached as ``./mug`` (or a
:class:`~pathlib.Path`).
"""

from __future__ import annotations

import copy
import functools
import re
from pathlib import Path

from graff.objects.asset import ObjectAsset
from graff.objects.builtin import builtin_names, make_builtin
from graff.objects.contactdb import contactdb_names, default_contactdb_root, load_contactdb
from graff.objects.mesh_import import MESH_SUFFIXES, import_mesh

CONTACTDB_PREFIX = "contactdb:"
_SEEDED = re.compile(r"^(?P<category>.+)-(?P<seed>\d+)$")


def resolve_object(
    spec: str | Path | ObjectAsset,
    contactdb_root: str | Path | None = None,
    seed: int | None = None,
) -> ObjectAsset:
    """The object named by ``spec`` (see the module docstring for the accepted forms).

    ``seed`` picks the instance of a built-in category named without one (default 0).
    Raises ValueError, in one line, for a spec that matches none of the forms.
    """
    if isinstance(spec, ObjectAsset):
        return spec
    if isinstance(spec, str):
        if spec.startswith(CONTACTDB_PREFIX):
            return load_contactdb(spec[len(CONTACTDB_PREFIX) :], contactdb_root)
        if spec in builtin_names():
            return make_builtin(spec, seed=seed or 0)
        seeded = _SEEDED.match(spec)
        if seeded and seeded["category"] in builtin_names():
            if seed is not None and seed != int(seeded["seed"]):
                raise ValueError(f"object {spec!r} names seed {seeded['seed']} but seed={seed}")
            return make_builtin(seeded["category"], seed=int(seeded["seed"]))
    path = Path(spec)
    if path.is_dir():
        return ObjectAsset.load(path)
    if path.suffix.lower() in MESH_SUFFIXES:
        return import_mesh(path)
    raise ValueError(
        f"unknown object {str(spec)!r}: expected a built-in name ({', '.join(builtin_names())}; "
        f"'NAME-SEED' for another instance), '{CONTACTDB_PREFIX}NAME', an exported object "
        f"folder or a mesh file ({', '.join(MESH_SUFFIXES)})"
    )


def list_objects(contactdb_root: str | Path | None = None) -> list[dict]:
    """Summary rows (:meth:`ObjectAsset.summary`): each built-in category at seed 0, then
    each ContactDB object found (named ``contactdb:NAME``). Summaries are cached per process."""
    rows = [_builtin_summary(name) for name in builtin_names()]
    root = contactdb_root if contactdb_root is not None else default_contactdb_root()
    if root is not None:
        key = str(Path(root).resolve())
        rows += [_contactdb_summary(key, name) for name in contactdb_names(root)]
    return copy.deepcopy(rows)


@functools.cache
def _builtin_summary(name: str) -> dict:
    return make_builtin(name).summary()


@functools.cache
def _contactdb_summary(root: str, name: str) -> dict:
    return load_contactdb(name, root).summary()
