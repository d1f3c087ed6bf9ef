"""Where numba keeps the compiled kernels: one cache folder per version of the pipeline's source.

numba's on-disk cache is keyed on each function's own file, not on the functions it calls from other
modules: change ``angle.py`` and the cached ``kernel.run_block`` that inlines it would silently run the
old code. Keying the whole cache folder on a hash of every ``pipeline/*.py`` file rules that out.
The base folder is ``$NUMBA_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/kneetrack/numba`` (~/.cache).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba


def source_hash() -> str:
    """12 hex digits over the bytes of every Python file of the pipeline package."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha1(usedforsecurity=False)
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:12]


def folder() -> Path:
    """The cache folder for this source version."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "kneetrack",
        "numba",
    )
    return Path(base) / source_hash()


def configure() -> Path:
    """Point numba's cache at the folder for this source version (before any kernel is compiled)."""
    path = folder()
    numba.config.CACHE_DIR = str(path)  # type: ignore[attr-defined]
    return path


def compiled() -> bool:
    """Whether this source version's main kernel is in the cache (else the first run compiles it)."""
    return any(folder().rglob("kernel.run_block-*.nbi"))
