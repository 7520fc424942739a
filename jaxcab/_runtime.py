"""Process-wide settings jaxcab relies on: float64 and the persistent XLA compilation cache.

The bottom layer: imports nothing of jaxcab, and jax only when it is already imported or
when the compilation cache is switched on.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

CACHE_DIR_ENV = "JAXCAB_CACHE_DIR"
"""Environment variable naming the compilation-cache folder (default ``~/.cache/jaxcab/xla``)."""
NO_CACHE_ENV = "JAXCAB_NO_COMPILE_CACHE"
"""Set to ``1`` to keep :func:`enable_compilation_cache` from switching the cache on."""


def enable_float64() -> None:
    """Switch JAX to float64 for this process (and the processes it starts).

    If jax is already imported, ``jax.config.update("jax_enable_x64", True)``; in any case
    ``JAX_ENABLE_X64=1`` is set in ``os.environ``, which jax reads when it is first imported,
    so that ``import jaxcab`` itself need not import jax.
    """
    os.environ["JAX_ENABLE_X64"] = "1"
    jax = sys.modules.get("jax")
    config = getattr(jax, "config", None)
    if config is not None:
        config.update("jax_enable_x64", True)


def default_cache_dir() -> Path:
    """The compilation-cache folder: ``$JAXCAB_CACHE_DIR`` or ``~/.cache/jaxcab/xla``."""
    env = os.environ.get(CACHE_DIR_ENV)
    return Path(env) if env else Path.home() / ".cache" / "jaxcab" / "xla"


def enable_compilation_cache(path: str | Path | None = None, *,
                             min_compile_time_s: float = 1.0) -> Path | None:
    """Keep XLA's compiled programs on disk, so that a later process compiling the same
    functions for the same shapes (the next demo case, a rerun, a campaign worker) loads them
    instead of compiling again.

    ``path``: the folder (default :func:`default_cache_dir`); programs that took less than
    ``min_compile_time_s`` seconds to compile are not stored. Returns the folder, or ``None``
    (cache left off) when ``$JAXCAB_NO_COMPILE_CACHE`` is ``1`` or the folder cannot be made.
    ``TypeError`` / ``ValueError`` for a ``min_compile_time_s`` that is not a number >= 0.
    Imports jax.
    """
    if isinstance(min_compile_time_s, bool) or not isinstance(min_compile_time_s, int | float):
        raise TypeError(f"min_compile_time_s must be a number (seconds), got "
                        f"{type(min_compile_time_s).__name__}")
    if not min_compile_time_s >= 0:
        raise ValueError(f"min_compile_time_s must be >= 0 seconds, got {min_compile_time_s}")
    if os.environ.get(NO_CACHE_ENV) == "1":
        return None
    folder = Path(path) if path is not None else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    return folder


def lazy_exports(package: str, exports: dict[str, str], submodules: frozenset[str] = frozenset()):
    """Module ``__getattr__`` and ``__dir__`` for ``package``: each name of ``exports``
    (name -> module) is imported from its module when first used, each of ``submodules`` is
    imported as ``package.name``; the value is then cached in the package's namespace."""
    import importlib

    namespace = vars(sys.modules[package])

    def __getattr__(name: str):
        if name in exports:
            value = getattr(importlib.import_module(exports[name]), name)
        elif name in submodules:
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        namespace[name] = value  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *exports, *submodules})

    return __getattr__, __dir__
