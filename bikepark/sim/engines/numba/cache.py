"""numba's compile cache, keyed on every source file the kernels compile.

numba's ``cache=True`` keys a function's cache on the content of *its own* source
file and its own bytecode; it does not notice a change in the source of a function
it calls. The kernels call the law, the plant, the controllers and the metrics, so
with plain ``cache=True`` an edit of the law would leave a stale compiled law inside
the cached kernels. Every dispatcher here therefore gets a :class:`BikeparkCache`:
numba's own :class:`numba.core.caching.FunctionCache`, with a locator whose source
stamp is the SHA-256 of every Python file of the numerical core (``bikepark/plant``,
``bikepark/controllers``, ``bikepark/sim``) and of the Runge-Kutta tableaus (any edit
of any of them recompiles everything), and of every other file the function was
compiled from (a plugin's module, and those of the functions it calls:
:func:`bikepark.sim.engines.numba.compiler.sources_of`), so an edit of a plugin
recompiles what it reaches and nothing else. It is stored in a ``numba`` subdirectory of
``bikepark/__pycache__`` (or of ``$NUMBA_CACHE_DIR`` when set, or of the user cache
directory when the package directory is read-only). Compiling is thus paid once per
machine and source version, and once even when several processes start together on a
cold cache (:func:`compile_once`). This relies on numba's caching classes
(``FunctionCache``, ``CompileResultCacheImpl``, the ``*CacheLocator`` classes and the
dispatcher's ``_cache`` attribute); ``tests/test_engine.py`` checks that the stamp is
in force.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
from pathlib import Path

import numba
from numba.core import caching

#: The package root (``bikepark/``).
PACKAGE = Path(__file__).resolve().parents[3]
#: Directories whose Python files the kernels compile (directly or through the law).
CORE_DIRS = ("plant", "controllers", "sim")


def cache_dirs() -> list[Path]:
    """Candidate directories of the compile cache, in numba's locator order."""
    dirs = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        dirs.append(Path(os.environ["NUMBA_CACHE_DIR"]) / "bikepark")
    dirs.append(PACKAGE / "__pycache__" / "numba")
    dirs.append(Path(os.path.expanduser("~")) / ".cache" / "bikepark")
    return dirs


@contextlib.contextmanager
def compile_lock(name: str):
    """Hold the machine-wide lock ``name`` (``flock`` on ``<name>.lock`` in the first
    writable :func:`cache_dirs` entry) while a kernel is compiled or loaded.

    Processes that start at once on a cold cache (a pool's workers warming up, test
    workers) would each compile the same kernel, paying its CPU time and memory once per
    process; under the lock one compiles and saves, and the others wait and then load
    what it saved. The kernel releases a lock whose holder dies. Without a writable
    directory there is no lock (each process compiles, as numba alone does).
    """
    handle = None
    for directory in cache_dirs():
        try:
            directory.mkdir(parents=True, exist_ok=True)
            handle = open(directory / f"{name}.lock", "a")  # closed below
            break
        except OSError:
            continue
    if handle is None:
        yield
        return
    try:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    finally:
        handle.close()  # releases the lock


def compile_once(dispatcher, name: str, *args):
    """``dispatcher(*args)``; its first call in this process compiles it for the types of
    ``args`` (or loads that from the cache) under :func:`compile_lock` ``name``, so that
    processes starting together compile it once and the others load it."""
    if not dispatcher.signatures:
        with compile_lock(name):
            dispatcher.compile(tuple(numba.typeof(a) for a in args))
    return dispatcher(*args)


def core_sources(package: Path = PACKAGE) -> list[Path]:
    """Every Python file of the numerical core under ``package`` (bikepark's own by
    default), in a fixed order."""
    files = []
    for d in CORE_DIRS:
        files.extend(sorted((package / d).rglob("*.py")))
    return files


_EXTRA: list[bytes] = []


def add_to_stamp(data: bytes) -> None:
    """Fold ``data`` (e.g. tableau coefficients compiled in as constants) into the stamp;
    call before the first kernel is compiled or loaded."""
    global _STAMP
    _EXTRA.append(data)
    _STAMP = None


_STAMP: str | None = None


def source_stamp(package: Path | None = None) -> str:
    """SHA-256 of :func:`core_sources` and of what :func:`add_to_stamp` added: of the
    installed package (computed once a process), or of the tree ``package`` (a copy of
    bikepark's numerical core, computed anew)."""
    global _STAMP
    if package is not None:
        return _stamp_of(package)
    if _STAMP is None:
        _STAMP = _stamp_of(PACKAGE)
    return _STAMP


def _stamp_of(package: Path) -> str:
    h = hashlib.sha256()
    for path in core_sources(package):
        h.update(path.relative_to(package).as_posix().encode())
        h.update(path.read_bytes())
    for data in _EXTRA:
        h.update(data)
    return h.hexdigest()


#: Attribute of a function compiled with :func:`jit`: its source files outside the
#: numerical core (set by :mod:`.compiler`).
EXTRA_SOURCES = "_bikepark_sources"


def extra_digest(extra) -> str:
    """SHA-256 of the contents of the files ``extra`` (not their paths: the same plugin
    in another folder loads what was compiled); "" without files. A file that cannot be
    read counts as its path (its function then recompiles once it can)."""
    if not extra:
        return ""
    digests = []
    for path in extra:
        try:
            digests.append(hashlib.sha256(Path(path).read_bytes()).hexdigest())
        except OSError:
            digests.append(f"unreadable {path}")
    return hashlib.sha256("".join(sorted(digests)).encode()).hexdigest()


def function_stamp(extra) -> str:
    """:func:`source_stamp` with the contents of the files ``extra`` (paths outside the
    core) folded in (:func:`extra_digest`)."""
    digest = extra_digest(extra)
    if not digest:
        return source_stamp()
    return hashlib.sha256((source_stamp() + digest).encode()).hexdigest()


class _StampMixin:
    def _extra(self, py_func):
        # stamped now, as the function is made from the sources just imported: an edit
        # while it compiles then leaves a stamp that the next run does not match
        extra = tuple(sorted(getattr(py_func, EXTRA_SOURCES, ())))
        self._stamp = function_stamp(extra)
        # each version of a plugin in files of its own: numba keeps one stamp per file,
        # so two versions in one file (a plugin and its edit) would recompile in turn
        self._variant = extra_digest(extra)[:16]

    def get_source_stamp(self):
        return self._stamp

    def get_disambiguator(self):
        base = super().get_disambiguator()
        return f"{base}-{self._variant}" if self._variant else base


class _UserProvidedLocator(_StampMixin, caching.UserProvidedCacheLocator):
    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._cache_path = os.path.join(self._cache_path, "bikepark")
        self._extra(py_func)


class _InTreeLocator(_StampMixin, caching.InTreeCacheLocator):
    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._cache_path = os.path.join(str(PACKAGE / "__pycache__"), "numba")
        self._extra(py_func)


class _UserWideLocator(_StampMixin, caching.UserWideCacheLocator):
    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._cache_path = os.path.join(self._cache_path, "bikepark")
        self._extra(py_func)


class _CacheImpl(caching.CompileResultCacheImpl):
    _locator_classes = [_UserProvidedLocator, _InTreeLocator, _UserWideLocator]


class BikeparkCache(caching.FunctionCache):
    """numba's function cache with a source stamp covering the whole numerical core."""

    _impl_class = _CacheImpl


def jit(func, **options):
    """``numba.njit(**options)(func)`` with the :class:`BikeparkCache` attached.

    ``error_model="numpy"``: a division by zero gives inf/NaN, which the kernels
    detect and report, instead of raising out of the chunk.

    ``fastmath={"contract"}``: LLVM may fuse a multiply and an add into one FMA (one
    rounding instead of two). No other fast-math flag: no reassociation, no reciprocal
    or approximate functions, NaN and inf kept, so the two-sum of
    :func:`bikepark.controllers.polar_bicycle.psi` (additions only, of an exact
    product ``0.5 r``) stays exact; ``tests/test_engine.py`` compares the compiled law
    with numpy's.
    """
    options.setdefault("error_model", "numpy")
    options.setdefault("fastmath", {"contract"})
    options.setdefault("cache", True)
    dispatcher = numba.njit(**options)(func)
    if options["cache"]:
        dispatcher._cache = BikeparkCache(func)
    return dispatcher
