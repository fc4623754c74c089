"""Writing files so that a reader never sees half of one: each is written to a temporary file in
the same folder (created exclusively under an unpredictable name, :func:`tempfile.mkstemp`:
``O_CREAT | O_EXCL``, so a planted file or symlink is never followed), flushed to disk, renamed
over the target (:func:`os.replace` is atomic on one file system) and the folder synced so the
rename survives a crash. One implementation for every file the package writes (the Rust core's
is ``hiball::error::write_atomic``, the same steps)."""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
import os
import tempfile
import uuid
from typing import IO, Any, Callable, Iterator

__all__ = [
    "write_atomic",
    "write_text_atomic",
    "save_figure",
    "stamped",
    "read_text",
    "begin_output_set",
    "finish_output_set",
    "check_output_set",
    "MANIFEST",
]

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
    # ``.NAME.tmp-`` and a random suffix, as the core names its temporaries (found and removed by
    # :func:`begin_output_set` after a kill)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(target)}.tmp-", suffix=suffix, dir=folder)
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


def read_text(path: str | os.PathLike[str], what: str, max_bytes: int | None = None) -> str:
    """The text of the input file ``path`` (a ``what``, e.g. ``"LED database"``): at most
    ``max_bytes`` long (default: the core's ``MAX_CONFIG_BYTES``, 64 MiB; a device such as
    ``/dev/zero`` is refused there, not read to the end of memory), UTF-8. Errors name the file:
    :class:`OSError` when it cannot be read, ``ValueError`` when it is too long or not UTF-8
    (with the line and byte offset of the first bad byte). The core's ``hiball::files::read_text``."""
    from ._hiball import read_text_file

    return read_text_file(os.fspath(path), what, max_bytes)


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


# --- a folder of files written as one set (``hiball simulate --out DIR``) -------------------------

#: The manifest that ties the files of one ``--out DIR`` together.
MANIFEST = "manifest.json"
#: Its ``format``.
MANIFEST_FORMAT = "hiball-run-files"
#: The files a run writes into an ``--out`` folder: one found beside a manifest that does not
#: list it is from another run, and is refused by :func:`check_output_set`.
SET_FILES = ("estimate.tum", "truth.tum", "leds.json", "walk-leds.json")


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_manifest(folder: str, doc: dict[str, Any]) -> None:
    write_text_atomic(os.path.join(folder, MANIFEST), json.dumps(doc, indent=1, sort_keys=True) + "\n")


def begin_output_set(folder: str | os.PathLike[str], names: list[str]) -> str:
    """Start writing the files ``names`` into ``folder`` as one set; returns the run id.

    Removes the temporary files an earlier, killed run left there (``.NAME.tmp-*`` of these
    names), then marks the folder's manifest as being written by this run (``complete: false``):
    until :func:`finish_output_set`, readers refuse these files, so a kill part-way never lets a
    new file be paired with an old one."""
    d = os.fspath(folder)
    os.makedirs(d, exist_ok=True)
    mine = [f".{n}.tmp-" for n in (*names, MANIFEST)]
    for entry in os.listdir(d):
        if any(entry.startswith(p) for p in mine):
            try:
                os.unlink(os.path.join(d, entry))
            except OSError:
                pass
    run_id = uuid.uuid4().hex
    _write_manifest(d, {"format": MANIFEST_FORMAT, "version": 1, "run_id": run_id, "complete": False, "names": list(names)})
    return run_id


def finish_output_set(folder: str | os.PathLike[str], run_id: str, names: list[str]) -> None:
    """Record the files ``names`` (now written) in ``folder``'s manifest with their SHA-256 and
    size, and mark the set complete."""
    d = os.fspath(folder)
    files: dict[str, dict[str, Any]] = {}
    for n in names:
        p = os.path.join(d, n)
        files[n] = {"sha256": _sha256(p), "bytes": os.path.getsize(p)}
    _write_manifest(d, {"format": MANIFEST_FORMAT, "version": 1, "run_id": run_id, "complete": True, "names": list(names), "files": files})


def check_output_set(path: str | os.PathLike[str]) -> None:
    """Check that the file ``path`` belongs to the run its folder's manifest records, when the
    folder has one (an ``--out`` folder). Raises ``ValueError`` naming the file when the run that
    wrote the folder did not finish, when the file's SHA-256 differs from the manifest's (it is
    from another run, or was changed), or when it is one of a run's files that the manifest does
    not list. A folder without a manifest (made by hand, or by an older version) is not checked."""
    p = os.fspath(path)
    folder, name = os.path.split(os.path.abspath(p))
    mpath = os.path.join(folder, MANIFEST)
    if name == MANIFEST or not os.path.isfile(mpath):
        return
    try:
        doc = json.loads(read_text(mpath, "run manifest"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{mpath}:{e.lineno}: not valid JSON: {e.msg}") from None
    if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT:
        return  # someone else's manifest.json
    run_id = doc.get("run_id")
    names = doc.get("names") or []
    if not doc.get("complete"):
        if name in names or name in SET_FILES:
            raise ValueError(f"{p}: the run that was writing {folder} (run {run_id}) did not finish, so its files may come from two runs; run it again")
        return
    files = doc.get("files") or {}
    if name not in files:
        if name in SET_FILES:
            raise ValueError(f"{p}: not one of the files of the run recorded in {mpath} (run {run_id}): it is from another run")
        return
    if _sha256(p) != files[name].get("sha256"):
        raise ValueError(f"{p}: its SHA-256 differs from the one {mpath} records for run {run_id}: the file is from another run or was changed since; run again")
