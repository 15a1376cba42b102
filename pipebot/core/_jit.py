"""The one place that knows about numba: the compile decorators and where their cache lives.

numba is a required dependency (pyproject.toml); there is no plain-Python fallback. Every compiled
function of pipebot is made with one of the decorators below:

- :func:`njit`: a kernel compiled in nopython mode, cached on disk, with numpy's error model
  (a float division by zero gives inf/nan, as numpy does, instead of raising);
  ``inline=True`` inlines it into its compiled callers (numba's IR inlining: small helpers of a hot
  loop); ``refcount=False`` compiles it without numba's reference-counting runtime (NRT), which
  drops the atomic incref/decref on every array argument and view, for a kernel that only reads and
  writes the arrays it is given (no allocation, no array returned);
- :func:`njit_sums`: the same without reference counting, with sums allowed to be reassociated
  (``fastmath={"reassoc", "nsz"}``) so that LLVM vectorises the reductions; a sum then differs from
  a left-to-right loop's in its last bits, the same on every run.

The cache. numba checks a cached function against its own source file only, not against the files
of the kernels it calls (the closed loop calls the plant's, the controller's and the sensors'), so
an edit in one of those would leave a stale compiled loop. The cache is therefore kept in a folder
named by a hash of every source file of :mod:`pipebot.core` (:func:`cache_dir`): any edit of the core
starts a fresh cache, and a kernel is never loaded compiled from other code. The folder is under the
platform's cache directory (``$PIPEBOT_CACHE_DIR/numba`` when that is set, else ``NUMBA_CACHE_DIR``
when set, else e.g. ``~/.cache/pipebot/numba``), never inside the installed package.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
from numba import njit as _numba_njit

try:  # numba's (underscored) option to compile without its reference-counting runtime
    from numba.core.cpu import CPUTargetOptions as _CPUTargetOptions

    _NRT_OPTION = hasattr(_CPUTargetOptions, "_nrt")
except ImportError:  # pragma: no cover - another numba layout: keep the runtime
    _NRT_OPTION = False

__all__ = ["cache_dir", "kernels_cached", "njit", "njit_sums", "source_hash"]

_CORE = Path(__file__).resolve().parent


def source_hash() -> str:
    """SHA-256 (16 hex digits) of every ``.py`` file under :mod:`pipebot.core`, by relative path."""
    h = hashlib.sha256()
    for path in sorted(_CORE.rglob("*.py")):
        h.update(str(path.relative_to(_CORE)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _base_cache_dir() -> Path:
    if os.environ.get("PIPEBOT_CACHE_DIR"):
        return Path(os.environ["PIPEBOT_CACHE_DIR"]) / "numba"
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pipebot" / "numba"


_CACHE_DIR = _base_cache_dir() / source_hash()


def cache_dir() -> Path:
    """Where this build of the core keeps its compiled kernels (see the module docstring)."""
    return _CACHE_DIR


def kernels_cached() -> bool:
    """Whether this build's kernels were compiled before (numba's index files are in the cache):
    if not, the first run compiles them (up to a minute), which a user should be told."""
    return _CACHE_DIR.is_dir() and any(_CACHE_DIR.rglob("*.nbi"))


# numba reads its cache folder when a function is decorated: set it before any kernel exists.
numba.config.CACHE_DIR = str(_CACHE_DIR)


def _options(*, inline: bool = False, refcount: bool = True, fastmath=None) -> dict:
    opts = {"cache": True, "error_model": "numpy", "inline": "always" if inline else "never"}
    if fastmath:
        opts["fastmath"] = fastmath
    if not refcount and _NRT_OPTION:
        opts["_nrt"] = False
    return opts


def njit(fn=None, *, inline: bool = False, refcount: bool = True):
    """Compile ``fn`` with numba (cached on disk). See the module docstring for the options."""
    opts = _options(inline=inline, refcount=refcount)
    return _numba_njit(**opts)(fn) if fn is not None else _numba_njit(**opts)


def njit_sums(fn):
    """:func:`njit` without reference counting, with reassociable sums (module docstring)."""
    return _numba_njit(**_options(refcount=False, fastmath={"reassoc", "nsz"}))(fn)
