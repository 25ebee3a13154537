"""Output files: written atomically (a temporary file beside the target, then a rename),
with the mode the umask gives any new file, into folders checked before the work starts."""
from __future__ import annotations

import contextlib
import csv
import glob
import io
import os
import secrets
from pathlib import Path


def _create_temporary(path: Path, name: Path | None = None) -> Path:
    """A new empty file beside ``path``; an error names ``name`` (default ``path``), the user's
    target, not the temporary file."""
    # not tempfile.mkstemp: it creates mode 0600 whatever the umask; os.open applies
    # the umask to 0666 as any ordinary new file gets, and O_EXCL keeps the name ours
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp{path.suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise type(exc)(exc.errno, exc.strerror, str(name or path)) from None
    raise FileExistsError(f"{path}: could not create a temporary file beside it")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    On any exception — ``KeyboardInterrupt`` included — the temporary file is removed
    and ``path`` is left as it was. The suffix of ``path`` is kept (writers such as
    OpenCV choose the format by it).
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"output file: {path} is a folder")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_temporary(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        if exc.errno is None:
            raise
        # name the user's target (a full disk, a quota), not the temporary file
        raise type(exc)(exc.errno, exc.strerror, str(path)) from None
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)


def csv_text(rows) -> str:
    r"""Rows (dicts sharing the first row's keys) as CSV text with a header, ``\n`` line ends.

    Example:
        >>> csv_text([{"a": 1, "b": 2}])
        'a,b\n1,2\n'
    """
    rows = list(rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def write_text(path, text: str) -> Path:
    """Write ``text`` as UTF-8, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def save_figure(fig, path, **kwargs) -> Path:
    """Save a :class:`matplotlib.figure.Figure` atomically, in the format its suffix names (default PNG).

    ``kwargs`` go to :meth:`~matplotlib.figure.Figure.savefig` (``dpi``, ``bbox_inches``, …).
    The library draws on ``Figure`` objects, which no pyplot state holds; a figure made by
    ``pyplot`` (a script's) is closed after saving so that pyplot lets go of it.

    Example:
        >>> import tempfile, pathlib
        >>> from matplotlib.figure import Figure
        >>> fig = Figure(figsize=(2, 1))
        >>> _ = fig.subplots().plot([0, 1], [1, 0])
        >>> save_figure(fig, pathlib.Path(tempfile.mkdtemp()) / "line.png").read_bytes()[:4]
        b'\\x89PNG'
    """
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=Path(path).suffix.lstrip(".") or "png", **kwargs)
    finally:
        if getattr(fig.canvas, "manager", None) is not None:
            import matplotlib.pyplot as plt

            plt.close(fig)
    return Path(path)


def prepare_output_dir(path: str | os.PathLike) -> Path:
    """Make sure ``path`` is a folder this process can write to, creating it if needed.

    Run before long work so that a bad output location fails at once.

    Raises:
        FileExistsError: ``path`` exists and is not a folder.
        PermissionError / OSError: the folder cannot be created or written.

    Example:
        >>> import tempfile, pathlib
        >>> root = pathlib.Path(tempfile.mkdtemp())
        >>> prepare_output_dir(root / "a" / "b").is_dir()
        True
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"output folder: {path} exists and is not a folder")
    path.mkdir(parents=True, exist_ok=True)
    # a real probe: os.access says nothing about read-only mounts or ACLs
    probe = _create_temporary(path / "write-probe", name=path)
    os.unlink(probe)
    return path


def prepare_output_file(path: str | os.PathLike) -> Path:
    """Check, before the work, that ``path`` can be written: not a folder, its folder writable."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"output file: {path} is a folder")
    try:
        prepare_output_dir(path.parent)
    except OSError as exc:
        # the user's target, not its folder: "/proc: No such file" said nothing about /proc/x.png
        raise type(exc)(exc.errno, f"cannot be written ({exc.strerror} in {path.parent})", str(path)) from None
    return path


STAGING = ".{name}.new-"
RETIRED = ".{name}.old-"


def _missing_ancestor(path: Path) -> Path | None:
    """The outermost folder of ``path``'s parents that does not exist yet (None: all exist)."""
    first = None
    for parent in [path.parent, *path.parent.parents]:
        if parent.exists():
            break
        first = parent
    return first


def _remove_empty(folder: Path, outermost: Path) -> None:
    """Remove ``folder`` and its parents up to ``outermost`` while they are empty."""
    for path in [folder, *folder.parents]:
        try:
            path.rmdir()
        except OSError:
            return
        if path == outermost:
            return


def _clean_leftovers(final: Path) -> None:
    """Remove the staging and retired folders a killed run (SIGKILL) left beside ``final``."""
    import shutil

    for pattern in (STAGING, RETIRED):
        for old in final.parent.glob(glob.escape(pattern.format(name=final.name)) + "*"):
            shutil.rmtree(old, ignore_errors=True)


def _is_previous_output(folder: Path, owned) -> bool:
    """Whether ``folder`` may be replaced without ``overwrite``: empty, or holding every name in ``owned``."""
    return not any(folder.iterdir()) or all((folder / name).exists() for name in owned)


@contextlib.contextmanager
def staged_output(out: str | os.PathLike, owned=("report.md",), overwrite: bool = False):
    """Yield a fresh folder beside ``out`` to write a run's output into; when the block finishes
    it replaces ``out`` whole. Every command that writes an output folder goes through it.

    The policy, checked at entry, before the work:

    - ``out`` missing or empty: it is created when the block finishes (with any missing parents).
    - ``out`` holds a previous output of the command, i.e. every name in ``owned`` (the files the
      command always writes): it is replaced whole, so nothing of the previous run survives
      (its files the new run does not write included). The previous folder is moved aside for
      the instant of the swap, then removed.
    - ``out`` holds anything else: refused unless ``overwrite``, which replaces it as above.
    - ``out`` is a file: refused, ``overwrite`` or not. A symlinked ``out`` keeps its link: its
      target is replaced.

    A reader sees the previous output or the new one, never a mix: on any exception —
    ``KeyboardInterrupt`` included — the fresh folder is removed, ``out`` is left as it was, and
    no new folder remains (missing parents created for it are removed again while empty: the
    block may have kept something of its own beside ``out``). The folders a
    killed run (SIGKILL) left beside ``out`` (``.<name>.new-*``, ``.<name>.old-*``) are removed
    at entry.

    Raises:
        FileExistsError: ``out`` exists and is not a folder, or holds something other than a
            previous output (without ``overwrite``).
        PermissionError / OSError: the folder beside ``out`` cannot be created; the error names ``out``.

    Example:
        >>> import tempfile, pathlib
        >>> root = pathlib.Path(tempfile.mkdtemp())
        >>> with staged_output(root / "run") as tmp:
        ...     _ = (tmp / "report.md").write_text("new")
        >>> sorted(p.name for p in root.iterdir()), (root / "run" / "report.md").read_text()
        (['run'], 'new')
    """
    import shutil
    import signal
    import threading

    final = Path(out).expanduser()
    final = final.resolve() if final.is_symlink() else final
    if final.exists() and not final.is_dir():
        raise FileExistsError(f"output folder: {shown_path(final)} exists and is not a folder")
    if final.is_dir() and not overwrite and not _is_previous_output(final, owned):
        raise FileExistsError(f"output folder: {shown_path(final)} holds other files than a previous output "
                              f"(which has {', '.join(owned)}); choose another folder or pass --overwrite "
                              "to replace it")
    created = _missing_ancestor(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        _clean_leftovers(final)
        staging = Path(f"{final.parent / STAGING.format(name=final.name)}{secrets.token_hex(4)}")
        staging.mkdir()
        # a real probe: a folder can be made where its files cannot be written (ACLs)
        os.unlink(_create_temporary(staging / "write-probe", name=final))
    except OSError as exc:
        if "staging" in locals():
            shutil.rmtree(staging, ignore_errors=True)
        if created is not None:
            _remove_empty(final.parent, created)
        raise type(exc)(exc.errno, exc.strerror, str(final)) from None
    try:
        yield staging
        main = threading.current_thread() is threading.main_thread()
        # the two renames must not be split by a signal: a reader would find no output at all
        if main:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            retired = Path(f"{final.parent / RETIRED.format(name=final.name)}{secrets.token_hex(4)}")
            if final.exists():
                os.rename(final, retired)
            os.rename(staging, final)
        finally:
            if main:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
        shutil.rmtree(retired, ignore_errors=True)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
        if created is not None and not final.exists():
            _remove_empty(final.parent, created)


def check_output_dir(path: str | os.PathLike) -> Path:
    """Check, before the work and without creating anything, that folder ``path`` can be made or
    written: not a file, and its nearest existing folder writable (a real probe).

    Raises:
        FileExistsError / NotADirectoryError: ``path`` or one of its parents is a file.
        PermissionError / OSError: the nearest existing folder cannot be written; the error names ``path``.
    """
    path = Path(path).expanduser()
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"output folder: {path} exists and is not a folder")
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        raise NotADirectoryError(f"output folder: {path}: {existing} is a file, not a folder")
    probe = _create_temporary(existing / "write-probe", name=path)
    os.unlink(probe)
    return path


def shown_path(path: str | os.PathLike) -> str:
    """``path`` as text any terminal or UTF-8 file takes: bytes that are not UTF-8 shown as ``\\xNN``.

    Example:
        >>> shown_path("caf\\udce9")
        'caf\\\\xe9'
    """
    return os.fsencode(path).decode("utf-8", "backslashreplace")
