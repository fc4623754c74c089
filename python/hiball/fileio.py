"""Writing files so that a reader never sees half of one: each is written to a temporary file in
the same folder (created exclusively under an unpredictable name, :func:`tempfile.mkstemp`:
``O_CREAT | O_EXCL``, so a planted file or symlink is never followed), flushed to disk, renamed
over the target (:func:`os.replace` is atomic on one file system) and the folder synced so the
rename survives a crash. One implementation for every file the package writes (the Rust core's
is ``hiball::error::write_atomic``, the same steps)."""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import tempfile
from typing import IO, Any, Callable, Iterator

__all__ = ["write_atomic", "write_text_atomic", "save_figure", "stamped"]

#: The identity the figures written now belong to (see :func:`stamped`).
_IDENTITY: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar("hiball_identity", default=None)


@contextlib.contextmanager
def stamped(identity: dict[str, Any] | None) -> Iterator[None]:
    """Within the block, every figure :func:`save_figure` writes records ``identity`` (what it
    belongs to: the ceiling's layout digest, the simulated seed, the software, the units) in its
    PNG text chunks (``Software``, and ``Description``: ``identity: {json}``)."""
    token = _IDENTITY.set(identity)
    try:
        yield
    finally:
        _IDENTITY.reset(token)


def write_atomic(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None], suffix: str = "") -> None:
    """Call ``write(f)`` on a temporary binary file beside ``path``, sync it and move it over
    ``path``. The file gets an ordinary mode (not ``mkstemp``'s 0600). On any error the temporary
    file is removed and the error (an :class:`OSError` naming the path, for I/O) propagates."""
    target = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(target))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
        _sync_dir(folder)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _sync_dir(folder: str) -> None:
    """fsync a folder (its entries), where the platform allows opening one."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    data = text.encode("utf-8")
    def write(f: IO[bytes]) -> None:
        f.write(data)

    write_atomic(path, write)


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 150) -> None:
    """Write a matplotlib figure as a PNG to ``path`` atomically, with the identity of
    :func:`stamped` in its text chunks when one is set."""
    identity = _IDENTITY.get()
    metadata: dict[str, str] = {}
    if identity is not None:
        metadata = {"Software": str(identity.get("software", "hiball")), "Description": "identity: " + json.dumps(identity, sort_keys=True)}
    write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=dpi, metadata=metadata), suffix=".png")
