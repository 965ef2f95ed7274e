"""Where numba caches dsmp's compiled kernels, chosen before any kernel module is imported.

numba picks a cache folder when a ``cache=True`` function is declared, and raises
``RuntimeError: cannot cache function`` when none is writable.  :func:`configure` (run by
``import dsmp``) decides first, in this order: ``NUMBA_CACHE_DIR`` if it is a writable folder;
the package's own ``__pycache__`` folders; a user folder (``$XDG_CACHE_HOME/dsmp/numba``,
default ``~/.cache/dsmp/numba``); else no disk cache at all, said in one warning line (every
run then compiles the kernels again).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

PACKAGE = Path(__file__).resolve().parent
KERNEL_FOLDERS = ("sim", "control", "learn", "robots")  # the folders of cache=True modules
cached = True  # False once configure found no writable folder (the kernels compile each run)
WARNED = "DSMP_NUMBA_CACHE_WARNED"  # set once warned, so worker processes stay quiet
WARNING = ("warning: no writable folder for numba's cache (NUMBA_CACHE_DIR, the dsmp package, "
           "{user}): the kernels are compiled in every run (1-2 minutes); set "
           "NUMBA_CACHE_DIR to a writable folder")
DAMAGED = ("warning: numba's cache in {folder} could not be read or written ({reason}): the "
           "kernels are compiled in memory instead; delete the folder's *.nbi and *.nbc files, "
           "or set NUMBA_CACHE_DIR to a writable folder")


def writable(folder: Path) -> bool:
    """Whether ``folder`` exists or can be made, and a file can be created in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def user_folder(env: dict[str, str] | os._Environ[str] = os.environ) -> Path:
    """The per-user cache folder: ``$XDG_CACHE_HOME/dsmp/numba`` or ``~/.cache/dsmp/numba``."""
    base = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "dsmp" / "numba"


def choose(env: dict[str, str] | os._Environ[str] = os.environ,
           package_folders: list[Path] | None = None) -> Path | None:
    """The cache folder to give numba as ``NUMBA_CACHE_DIR``: ``env``'s own if usable, no
    folder (``PACKAGE``, i.e. numba's default beside the code) if the package is writable,
    the user folder, else ``None`` (no cache)."""
    given = env.get("NUMBA_CACHE_DIR")
    if given and writable(Path(given)):
        return Path(given)
    folders = package_folders if package_folders is not None else [
        PACKAGE / name / "__pycache__" for name in KERNEL_FOLDERS]
    if all(writable(f) for f in folders):
        return PACKAGE
    user = user_folder(env)
    return user if writable(user) else None


def configure() -> None:
    """Apply :func:`choose` to this process (and the workers it starts) before numba
    declares any kernel."""
    global cached
    choice = choose()
    if choice == PACKAGE:
        os.environ.pop("NUMBA_CACHE_DIR", None)  # numba's default: beside the code
    elif choice is not None:
        os.environ["NUMBA_CACHE_DIR"] = str(choice)
    else:
        os.environ.pop("NUMBA_CACHE_DIR", None)
        cached = False
        _disable_cache()
        if not os.environ.get(WARNED):
            os.environ[WARNED] = "1"
            sys.stderr.write(WARNING.format(user=user_folder()) + "\n")
        return
    _guard_cache_files()
    if "numba" in sys.modules:  # imported before dsmp: its configuration is already read
        from numba.core import config

        config.CACHE_DIR = os.environ.get("NUMBA_CACHE_DIR", "")


def _disable_cache() -> None:
    """Make ``cache=True`` a no-op: the kernels compile in memory only."""
    from numba.core.dispatcher import Dispatcher

    Dispatcher.enable_caching = lambda self: None  # type: ignore[method-assign]


def _guard_cache_files() -> None:
    """Make numba's reading and writing of a cache entry fail soft: a damaged index or data
    file, or a full disk, gives one warning line and an in-memory compile, not a traceback.
    numba's caching module is patched when it is first imported (importing it here would
    cost a second on every start)."""
    caching = sys.modules.get("numba.core.caching")
    if caching is not None:
        _guard(caching)
    elif not any(isinstance(f, _CachingHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _CachingHook())


class _CachingHook(importlib.abc.MetaPathFinder):
    """Patches ``numba.core.caching`` (:func:`_guard`) as it is imported."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != "numba.core.caching":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        execute = spec.loader.exec_module

        def exec_module(module: ModuleType) -> None:
            execute(module)
            _guard(module)

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


def _guard(caching: ModuleType) -> None:
    cache = caching.Cache
    if getattr(cache, "_dsmp_guarded", False):
        return
    load, save = cache.load_overload, cache.save_overload

    def load_overload(self: Any, sig: Any, target_context: Any) -> Any:
        try:
            return load(self, sig, target_context)
        except Exception as exc:  # any damage: compile instead
            _warn_damaged(self, exc)
            return None

    def save_overload(self: Any, sig: Any, data: Any) -> None:
        try:
            save(self, sig, data)
        except Exception as exc:  # the compiled code still runs
            _warn_damaged(self, exc)

    cache.load_overload, cache.save_overload = load_overload, save_overload
    cache._dsmp_guarded = True


_DAMAGE_WARNED = "DSMP_NUMBA_CACHE_DAMAGED"  # set once warned (worker processes stay quiet)


def _warn_damaged(cache: Any, exc: Exception) -> None:
    if os.environ.get(_DAMAGE_WARNED):
        return
    os.environ[_DAMAGE_WARNED] = "1"
    reason = " ".join(str(exc).split())[:120] or type(exc).__name__
    folder = getattr(cache, "cache_path", "?")
    sys.stderr.write(DAMAGED.format(folder=folder, reason=reason) + "\n")
