"""The directory a run or a tune writes: created, claimed for one spec, described.

:func:`make_dir` creates it or refuses it in one line; :func:`claim` (called with the
directory's lock held) keeps a directory of the same spec and format (a resume), clears
bikepark's own files under ``force``, and refuses another spec's results or foreign
files otherwise; :func:`identity` is what every stored part carries of what shaped it;
:func:`versions` lists what a manifest records of the software; :func:`holding` holds the
directory (created, locked, answering signals) while a run or a tune works in it;
:func:`interrupted_message` and :func:`storage_error` are the lines a stopped run or tune
ends with.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .. import __version__, interrupts
from ..errors import BikeparkError, OutputError, StorageError
from ..iotools import lock, rundir, schema
from ..iotools.rundir import RunDirError
from ..sim import engines

#: The errno of a file system that failed while results were written (disk full, file
#: too large, quota, I/O error): an environment failure, exit code 1; any other refused
#: write means the path cannot be used (exit code 2). docs/robustness.md.
FAILED_WRITE = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EIO})
#: Longest file name where the file system does not say [bytes].
NAME_MAX = 255


def short_path(path) -> str:
    """``path`` for a message, its middle elided beyond 120 characters (a name too long
    for the file system stays one readable line)."""
    text = str(path)
    return text if len(text) <= 120 else f"{text[:60]}...{text[-57:]}"


def cannot_write(exc: OSError, path) -> str:
    """``<file>: cannot write (<the system's reason>)``: the one wording of a write the
    file system refused (the file it names, else ``path``)."""
    return f"{short_path(exc.filename or path)}: cannot write ({exc.strerror or exc})"


def write_error(exc: OSError, path, then: str = "") -> BikeparkError:
    """A refused write of an output (a report, a clip, stdout) as one line,
    :func:`cannot_write` and ``then``: a :class:`~bikepark.errors.StorageError` (exit
    1) where the file system failed (:data:`FAILED_WRITE`), else an
    :class:`~bikepark.errors.OutputError` (exit 2: the path cannot be used)."""
    text = cannot_write(exc, path) + (f"; {then}" if then else "")
    return StorageError(text) if exc.errno in FAILED_WRITE else OutputError(text)


def check_output_dir(directory, what: str, hint: str = "") -> Path:
    """Create the output folder ``directory`` (``what``: ``"report folder"``...) and a
    file in it, before any work: a read-only or virtual file system, a file in the way,
    no permission or a name too long is one :class:`~bikepark.errors.OutputError`
    (``hint`` appended: how to write elsewhere). Returns the folder."""
    directory = Path(directory)
    try:
        make_dir(directory, what)
    except RunDirError as exc:
        raise OutputError(f"{exc}{hint}") from None
    probe = directory / f".bikepark-probe.{os.getpid()}.tmp"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644))
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{short_path(directory)}: cannot write into the {what} "
                          f"({exc.strerror or exc}){hint}") from None
    return directory


def check_name(path, what: str) -> None:
    """``path``'s file name fits the file system's limit (``NAME_MAX``), or one
    :class:`~bikepark.errors.OutputError` before any work."""
    path = Path(path)
    try:
        limit = os.pathconf(path.parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = NAME_MAX
    if len(os.fsencode(path.name)) > limit:
        raise OutputError(f"{short_path(path)}: cannot write the {what} "
                          f"({os.strerror(errno.ENAMETOOLONG)}: more than {limit} bytes)")


def make_dir(out_dir: Path, what: str) -> None:
    """Create ``out_dir`` (``what``: ``"run directory"``, ``"tune directory"``), or refuse
    it in one line (a file in the way, a name too long, a read-only or virtual file
    system such as ``/proc``)."""
    try:
        if out_dir.exists() and not out_dir.is_dir():
            raise RunDirError(f"{short_path(out_dir)}: exists and is not a directory")
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirError(f"{short_path(out_dir)}: cannot create the {what} "
                          f"({exc.strerror or exc})") from None


def claim(out_dir: Path, spec_hash: str, force: bool, fmt: str, kind: str,
          refuse: Callable[[dict], None]) -> dict | None:
    """The manifest of a resumable ``kind`` (``"run"``, ``"tune"``) of the same spec and
    format ``fmt`` in ``out_dir``, else None for a fresh start.

    Under ``force`` bikepark's own files of anything else are removed (a live lock is
    never broken: call with the lock held). Without it another manifest goes to
    ``refuse(manifest)``, which raises :class:`RunDirError` saying what it is, and
    foreign files are refused.
    """
    try:
        manifest = rundir.read_manifest(out_dir)
    except RunDirError:
        if not force:
            raise
        manifest = None
    if manifest is not None and manifest.get("format") == fmt \
            and manifest.get("spec_hash") == spec_hash:
        return manifest
    if force:
        rundir.clear_run(out_dir)
        return None
    if manifest is not None:
        refuse(manifest)
        raise RunDirError(f"{out_dir}: holds another bikepark {kind}")  # pragma: no cover
    if rundir.is_foreign(out_dir):
        raise RunDirError(f"{out_dir}: is not empty and holds no bikepark {kind}; use --force "
                          "to write into it anyway or --out for another directory")
    return None


class RunInterrupted(BikeparkError):
    """A run or a tune was interrupted (Ctrl-C, SIGTERM, SIGHUP); what is complete is kept
    for a resume. ``done`` of ``total`` chunks (generations) are kept."""

    def __init__(self, message: str, done: int, total: int):
        super().__init__(message)
        self.done = done
        self.total = total


def interrupted_message(kept: str, out_dir) -> str:
    """The line of an interrupted run or tune (docs/robustness.md); ``kept`` says what is
    kept: ``"3 of 50 chunks are"``, ``"2 generation(s) are"``."""
    return (f"interrupted: {kept} complete and kept in {short_path(out_dir)}; run the same "
            "command again to resume")


@contextmanager
def holding(out_dir: Path, what: str,
            kept: Callable[[], tuple[int, int, str]]) -> Iterator[None]:
    """The directory a run or a tune works in, from its creation to its last write:
    created (:func:`make_dir`, ``what``: ``"run directory"``, ``"tune directory"``),
    locked (:class:`bikepark.iotools.lock.RunLock`), and Ctrl-C, SIGTERM and SIGHUP,
    whatever runs inside (:func:`bikepark.interrupts.stopping_on_signals`), ending the
    work as :class:`RunInterrupted` with the line of what is kept: ``kept()`` gives
    ``(done, total, "3 of 50 chunks are")``, cheaply (it runs after the signal)."""
    with interrupts.stopping_on_signals():
        try:
            make_dir(out_dir, what)
            with lock.RunLock(out_dir):
                yield
        except KeyboardInterrupt:
            done, total, text = kept()
            raise RunInterrupted(interrupted_message(text, out_dir), done, total) from None


def storage_error(exc: OSError, out_dir, kept: str) -> StorageError:
    """A write the file system refused (disk full, file too large, read-only, I/O error)
    as one line naming the file and saying what is kept (``kept`` as in
    :func:`interrupted_message`)."""
    return StorageError(
        f"{cannot_write(exc, out_dir)}; {kept} complete and kept in "
        f"{short_path(out_dir)}: make room (or fix the file system) and run the same "
        "command again to resume")


def identity(fmt: str, spec_hash: str, options) -> dict:
    """What shapes the stored results of a run or a tune of format ``fmt`` whose spec has
    the hash ``spec_hash`` and the options ``options`` (engine, tolerances):
    :func:`bikepark.iotools.schema.identity`, which every stored part carries."""
    return schema.identity(fmt, spec_hash, options.engine, engines.METHODS[options.engine],
                           options.rtol, options.atol)


def versions(engine: str) -> dict:
    """The versions a manifest records: bikepark, Python and the libraries the results
    depend on (numba only for the numba engine)."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    out = {"bikepark": __version__, "python": platform.python_version()}
    libs = ["numpy", "scipy", "pyarrow", "PyYAML"] + (["numba"] if engine == "numba" else [])
    for lib in libs:
        try:
            out[lib] = version(lib)
        except PackageNotFoundError:  # pragma: no cover
            out[lib] = None
    return out


__all__ = ["FAILED_WRITE", "NAME_MAX", "RunInterrupted", "cannot_write", "check_name",
           "check_output_dir", "claim", "holding", "identity", "interrupted_message",
           "make_dir", "short_path", "storage_error", "versions", "write_error"]
