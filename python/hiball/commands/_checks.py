"""What every command shares at its edges: argument types that check files and folders while the
command line is parsed (so a bad input or output fails before any work starts), progress bars
that stay out of logs, and long computations that Ctrl-C stops at once."""

from __future__ import annotations

import argparse
import os
import sys
import threading
from typing import Any, Callable, TypeVar

T = TypeVar("T")
N = TypeVar("N", int, float)

__all__ = ["input_file", "output_file", "new_output_file", "output_folder", "check_output_file", "number", "progress_bar", "interruptible", "load_layout", "refuse_with_site"]


def number(parse: Callable[[str], N], noun: str, ok: Callable[[N], bool], rule: str) -> Callable[[str], N]:
    """An argparse ``type`` for a number: ``parse`` reads it (a :class:`ValueError` says the text
    is not ``noun``), ``ok`` checks it (failing, the message says it ``rule``)."""

    def check(text: str) -> N:
        try:
            v = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"{text!r} {rule}")
        return v

    return check


def check_output_file(path: str) -> str:
    """``path`` unchanged if a file can be written there: its folder exists and is writable and
    ``path`` is not itself a folder. Raises :class:`ValueError` naming the path otherwise."""
    folder = os.path.dirname(os.path.abspath(path)) or "."
    shown = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        raise ValueError(f"{path}: the folder {shown!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{path}: the folder {shown!r} is not writable")
    if os.path.isdir(path):
        raise ValueError(f"{path}: is a folder, not a file")
    return path


def output_file(text: str) -> str:
    """An argparse ``type`` for a file the command will write (see :func:`check_output_file`)."""
    try:
        return check_output_file(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def new_output_file(text: str) -> str:
    """An argparse ``type`` for a file the command will create and that must not exist yet (a
    recording, which is never written over another): :func:`output_file`, and not there."""
    path = output_file(text)
    if os.path.lexists(path):
        raise argparse.ArgumentTypeError(f"{path}: exists; a recording is never written over another (choose another name or remove it)")
    return path


def output_folder(text: str) -> str:
    """An argparse ``type`` for a folder the command will create or fill: it may not exist yet,
    but its parent must exist and be writable, and it must not be a file."""
    if os.path.exists(text) and not os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text}: is a file, not a folder")
    if not os.path.isdir(text):
        try:
            check_output_file(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    elif not os.access(text, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text}: the folder is not writable")
    return text


def input_file(text: str) -> str:
    """An argparse ``type`` for a file the command will read: it must exist and be a file."""
    if not os.path.exists(text):
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text}: is a folder, not a file")
    if not os.access(text, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text}: not readable")
    return text


def load_layout(path: str | None) -> Any:
    """The ceiling of the layout file ``path`` (``--layout``), or None (the built-in UNC lab)
    when it is None. Called before a command's work, so a malformed file (a
    :class:`hiball.ParseError` naming the file and line) fails first."""
    if path is None:
        return None
    from .._hiball import Ceiling

    try:
        return Ceiling.from_file(path)
    except ValueError as e:  # the message names the file and line; say which option gave it
        raise ValueError(f"--layout: {e}") from None


#: What a site names in its ``site.toml`` instead of each option (``--site DIR``).
SITE_NAMES = {
    "--path": "its balls and their paths",
    "--balls": "its balls",
    "--layout": "its ceiling",
}


def refuse_with_site(args: argparse.Namespace, flags: tuple[str, ...]) -> None:
    """With ``--site``, refuse each of ``flags`` that was given on the command line (its value
    is not None: the options default to None), since the site's file decides it. Raises
    :class:`ValueError` naming the first."""
    if getattr(args, "site", None) is None:
        return
    for flag in flags:
        if getattr(args, flag[2:].replace("-", "_"), None) is not None:
            raise ValueError(f"{flag}: the site names {SITE_NAMES[flag]} (site.toml); leave {flag} out with --site")


def progress_bar(**kwargs: Any) -> Any:
    """A tqdm bar on stderr that draws only when stderr is a terminal (``disable=None``), so logs
    and pipes get no carriage-return redraws."""
    from tqdm import tqdm

    kwargs.setdefault("file", sys.stderr)
    kwargs.setdefault("disable", None)
    return tqdm(**kwargs)


def interruptible(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` run on a helper thread while this one waits, so that Ctrl-C
    (:class:`KeyboardInterrupt`, which Python delivers only to the main thread and only between
    its own bytecodes) takes effect at once even while a long call into the Rust core holds no
    Python frame. On Ctrl-C the computation is abandoned: its thread is a daemon and dies with
    the process. Exceptions from ``fn`` propagate unchanged."""
    if threading.current_thread() is not threading.main_thread():
        return fn(*args, **kwargs)
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as e:  # handed to the waiting thread
            box["error"] = e

    worker = threading.Thread(target=target, name="hiball-compute", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
    if "error" in box:
        raise box["error"]
    return box["value"]  # type: ignore[no-any-return]
