"""Anatomies: procedural generators (``procedural``), their parameters (``params``), data model
(``data_model``) and files (``anatomy_files``).

These names are re-exported lazily (so ``python -m magdrake.models.anatomy.procedural`` runs
cleanly); the I/O, inspection and centerline-extraction modules of this package are imported
explicitly.
"""

_EXPORTS = {
    "ANATOMY_NAMES": "params",
    "AorticArchParams": "params",
    "BronchialTreeParams": "params",
    "StomachParams": "params",
    "VascularPhantomParams": "params",
    "default_params": "params",
    "Anatomy": "data_model",
    "Branch": "data_model",
    "EntryPoint": "data_model",
    "Target": "data_model",
    "bundled_anatomy_dir": "anatomy_files",
    "load_bundled_anatomy": "anatomy_files",
    "read_anatomy": "anatomy_files",
    "write_anatomy": "anatomy_files",
    "generate": "procedural",
    "generate_and_write": "procedural",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        from . import anatomy_files, data_model, params, procedural

        modules = {"params": params, "data_model": data_model, "anatomy_files": anatomy_files, "procedural": procedural}
        return getattr(modules[_EXPORTS[name]], name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
