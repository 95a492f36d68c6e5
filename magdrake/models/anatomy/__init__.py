"""Anatomies: procedural generators (``procedural``) and their data model.

The procedural API is re-exported lazily (so ``python -m
magdrake.models.anatomy.procedural`` runs cleanly); the I/O, inspection and
centerline-extraction modules of this package are imported explicitly.
"""

_EXPORTS = (
    "ANATOMY_NAMES",
    "Anatomy",
    "AorticArchParams",
    "Branch",
    "BronchialTreeParams",
    "EntryPoint",
    "StomachParams",
    "Target",
    "VascularPhantomParams",
    "bundled_anatomy_dir",
    "default_params",
    "generate",
    "generate_and_write",
    "load_bundled_anatomy",
    "read_anatomy",
    "write_anatomy",
)

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        from . import procedural

        return getattr(procedural, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
