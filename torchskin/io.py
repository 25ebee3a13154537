"""Output files: written atomically (a temporary file beside the target, then a rename),
with the mode the umask gives any new file, into folders checked before the work starts."""
from __future__ import annotations

import contextlib
import csv
import glob
import io
import math
import os
import secrets
import shutil
from pathlib import Path

import numpy as np

from .output_manifest import MANIFEST, clashes, holds_only, listed_files, manifest_text, merge, read_manifest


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


def csv_cell(v) -> str:
    """A CSV cell: a float to 6 significant digits (``nan`` for NaN), ``None`` empty, anything else ``str``."""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (float, np.floating)):
        return "nan" if math.isnan(v) else f"{float(v):.6g}"
    return "" if v is None else str(v)


def csv_text(rows, columns=(), *, cell=None, line_end: str = "\n", header=None) -> str:
    r"""Rows (dicts) as CSV text: ``columns`` then every other key in order of appearance, a missing
    key an empty cell; ``cell`` (e.g. :func:`csv_cell`) turns each value into its text (default: the
    ``csv`` module's own), ``line_end`` ends every line, ``header`` names the columns (default: their keys).

    Example:
        >>> csv_text([{"a": 1, "b": 2.0}, {"a": 3}], cell=csv_cell)
        'a,b\n1,2\n3,\n'
    """
    rows = list(rows)
    keys = list(columns)
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator=line_end)
    writer.writerow(keys if header is None else header)
    for r in rows:
        writer.writerow([r.get(k, "") if cell is None else cell(r.get(k, "")) for k in keys])
    return buf.getvalue()


def write_csv(path, rows, columns=(), *, cell=None, line_end: str = "\n", header=None) -> Path:
    """:func:`csv_text` of ``rows`` written to ``path``, atomically."""
    return write_text(path, csv_text(rows, columns, cell=cell, line_end=line_end, header=header))


def markdown_table(header, body, *, cell=str) -> str:
    """A Markdown table (no final line end): ``header`` names the columns, each row of ``body`` is
    one line, its values turned into text by ``cell``.

    Example:
        >>> print(markdown_table(["a", "b"], [[1, 2]]))
        | a | b |
        |---|---|
        | 1 | 2 |
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in body]
    return "\n".join(lines)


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
    for pattern in (STAGING, RETIRED):
        for old in final.parent.glob(glob.escape(pattern.format(name=final.name)) + "*"):
            shutil.rmtree(old, ignore_errors=True)


def _output_target(out) -> Path:
    """``out`` as the folder to write (a link's target), refused where no output folder can go."""
    final = Path(out).expanduser()
    final = final.resolve() if final.is_symlink() else final
    if final.exists() and not final.is_dir():
        raise FileExistsError(f"output folder: {shown_path(final)} exists and is not a folder")
    if os.path.ismount(final):
        # its files could not be moved in from beside it, nor the folder swapped
        raise FileExistsError(f"output folder: {shown_path(final)} is a mount point (the top of a file system); "
                              "choose a folder inside it")
    return final


def _previous_files(final: Path, owned, *, overwrite: bool, command: str | None = None) -> frozenset[str]:
    """The files of ``final``'s previous output (its manifest's list) that the run may replace or
    remove; refused where ``final`` holds anything but such an output of ``command`` (without
    ``overwrite``), or where a file the command always writes (``owned``) would replace one no
    manifest lists."""
    if not final.is_dir() or not any(final.iterdir()):
        return frozenset()
    try:
        manifest, problem = read_manifest(final), f"it holds no {MANIFEST}"
    except ValueError as exc:
        manifest, problem = None, str(exc)
    if manifest is not None and set(owned) <= manifest.files and (command is None or manifest.command == command):
        return manifest.files
    if manifest is not None:
        problem = f"its {MANIFEST} lists the output of {manifest.command or 'another command'}"
    if not overwrite:
        raise FileExistsError(f"output folder: {shown_path(final)} holds other files than a previous output "
                              f"({problem}); choose another folder, or pass --overwrite to write into it, "
                              "keeping the files no previous output lists")
    previous = manifest.files if manifest is not None else frozenset()
    _refuse_clashes(final, clashes(final, owned, previous))
    return previous


def _refuse_clashes(final: Path, found: list[str]) -> None:
    if found:
        shown = ", ".join(shown_path(n) for n in found[:5]) + (f" and {len(found) - 5} more" if len(found) > 5 else "")
        raise FileExistsError(f"output folder: {shown_path(final)} holds {shown}, which the run would replace "
                              f"but no previous output there lists in {MANIFEST}; nothing was changed: move "
                              "them away or choose another folder")


def _staging_beside(final: Path) -> Path:
    """A fresh, writable staging folder beside ``final`` (its missing parents made), after removing
    the ones a killed run left."""
    final.parent.mkdir(parents=True, exist_ok=True)
    _clean_leftovers(final)
    staging = Path(f"{final.parent / STAGING.format(name=final.name)}{secrets.token_hex(4)}")
    staging.mkdir()
    try:
        # a real probe: a folder can be made where its files cannot be written (ACLs)
        os.unlink(_create_temporary(staging / "write-probe", name=final))
    except OSError:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return staging


def _put_in_place(staging: Path, final: Path, previous: frozenset[str], command: str | None) -> None:
    """Write the manifest of ``staging``'s files, then swap ``staging`` in for ``final`` whole
    where ``final`` holds only ``previous``'s files, else move the files in one by one."""
    import signal
    import threading

    files, dirs = listed_files(staging)
    if final.is_dir():
        _refuse_clashes(final, clashes(final, files, previous))
    write_text(staging / MANIFEST, manifest_text(command, files))
    main = threading.current_thread() is threading.main_thread()
    # the renames must not be split by a signal: a reader would find no output at all, or a mix
    if main:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    retired = None
    try:
        if not final.exists() or holds_only(final, previous):
            if final.exists():
                retired = Path(f"{final.parent / RETIRED.format(name=final.name)}{secrets.token_hex(4)}")
                os.rename(final, retired)
            os.rename(staging, final)
        else:
            # a manifest of both runs' files first: a killed merge leaves every file it moved listed
            write_text(final / MANIFEST, manifest_text(command, previous | set(files)))
            merge(staging, final, [*files, MANIFEST], dirs, previous)
    finally:
        if main:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    if retired is not None:
        shutil.rmtree(retired, ignore_errors=True)


@contextlib.contextmanager
def staged_output(out: str | os.PathLike, owned=("report.md",), *, overwrite: bool = False,
                  command: str | None = None):
    """Yield a fresh folder beside ``out`` to write a run's output into; when the block finishes
    its files go into ``out``, with a manifest (``.torchskin-output.json``: ``command``, the
    torchskin version, the files written). Every command that writes an output folder goes
    through it.

    The policy, checked at entry, before the work:

    - ``out`` missing or empty: it is created when the block finishes (with any missing parents).
    - ``out`` holds a previous output of the command: a manifest that lists every name in
      ``owned`` (the files the command always writes). The files that manifest lists are
      replaced or removed, so nothing of the previous run survives; every other file (a user's,
      added after that run) is kept.
    - ``out`` holds anything else (no manifest, an unreadable one, another command's): refused
      unless ``overwrite``. With ``overwrite`` the run writes into it and removes the files a
      manifest there lists, but never replaces or removes any other file: a run that would write
      a file by the name of one it did not record writing is refused, before the work for the
      names in ``owned``, else when the block finishes, before anything in ``out`` changes.
    - ``out`` is a file, or a mount point (``/`` included): refused, ``overwrite`` or not. A
      symlinked ``out`` keeps its link: its target is written.

    A reader sees the previous output or the new one, never a mix, where ``out`` holds nothing but
    a previous output's files (the common case, checked again when the block finishes): the fresh
    folder then replaces ``out`` whole (the previous one moved aside for the instant of the swap,
    then removed). Where ``out`` holds other files too, those stay and the new files are moved
    in one by one, each atomically; SIGINT and SIGTERM wait until all are in, and a run killed
    (SIGKILL) in that instant leaves a mix whose files the manifest all lists, so the next run
    replaces them. On any exception — ``KeyboardInterrupt`` included — the fresh folder is
    removed, ``out`` is left as it was, and no new folder remains (missing parents created for
    it are removed again while empty: the block may have kept something of its own beside
    ``out``). The folders a killed run (SIGKILL) left beside ``out`` (``.<name>.new-*``,
    ``.<name>.old-*``) are removed at entry.

    Raises:
        FileExistsError: ``out`` exists and is not a folder, is a mount point, holds something
            other than a previous output (without ``overwrite``), or holds a file the run would
            replace that no manifest lists.
        PermissionError / OSError: the folder beside ``out`` cannot be created; the error names ``out``.

    Example:
        >>> import tempfile, pathlib
        >>> root = pathlib.Path(tempfile.mkdtemp())
        >>> with staged_output(root / "run", command="demo") as tmp:
        ...     _ = (tmp / "report.md").write_text("new")
        >>> sorted(p.name for p in (root / "run").iterdir()), (root / "run" / "report.md").read_text()
        (['.torchskin-output.json', 'report.md'], 'new')
    """
    final = _output_target(out)
    previous = _previous_files(final, owned, overwrite=overwrite, command=command)
    staging, created = _staging_with_parents(final)
    try:
        yield staging
        _put_in_place(staging, final, previous, command)
    finally:
        _discard_staging(staging, final, created)


def _staging_with_parents(final: Path) -> tuple[Path, Path | None]:
    """The fresh folder beside ``final`` and the outermost parent made for it (None: none); errors name ``final``."""
    created = _missing_ancestor(final)
    try:
        return _staging_beside(final), created
    except OSError as exc:
        if created is not None:
            _remove_empty(final.parent, created)
        raise type(exc)(exc.errno, exc.strerror, str(final)) from None


def _discard_staging(staging: Path, final: Path, created: Path | None) -> None:
    """Remove what is left of the fresh folder, and the parents created for it while ``final`` is missing."""
    if staging.exists():
        shutil.rmtree(staging, ignore_errors=True)
    if created is not None and not final.exists():
        _remove_empty(final.parent, created)


def check_apart(out, inputs: dict) -> None:
    """Refuse an output folder ``out`` that is, holds or lies inside one of ``inputs``
    (``{argument: path}``; a None path is skipped): the outputs would be written over the input.
    Compared as files, not names: links, ``..`` and a case-insensitive file system see through.

    Raises:
        InputError: naming ``--out``, the input's argument and both paths.
    """
    from .errors import InputError

    def identity(path: Path) -> tuple[int, int] | None:
        try:
            st = path.stat()
        except OSError:
            return None
        return st.st_dev, st.st_ino

    def chain(path) -> tuple[tuple[int, int] | None, set]:
        path = Path(os.path.realpath(Path(path).expanduser()))
        return identity(path), {identity(p) for p in path.parents} - {None}

    target, above_target = chain(out)
    for name, path in inputs.items():
        source, above_source = chain(path) if path is not None else (None, set())
        if source is None:
            continue
        how = ("is" if source == target else "lies inside" if source in above_target
               else "holds" if target in above_source else None)
        if how is not None:
            raise InputError(f"--out: {shown_path(out)} {how} the input {name} {shown_path(path)}; the outputs "
                             "would be written over it: choose an output folder outside the input")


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
