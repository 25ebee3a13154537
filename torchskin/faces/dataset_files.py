"""Finding a capture dataset's files: frames by name whatever the case of their suffix, subject
folders by their id in either Unicode normalization, and what a path is when it is not a
regular file (a folder, a dangling symbolic link, a FIFO, which a read would wait on forever)."""
from __future__ import annotations

import os
import stat
import unicodedata
from pathlib import Path
from typing import Iterable

from ..errors import DatasetError


def not_a_file(path: Path) -> str | None:
    """What ``path`` is when something is there but not a regular file to read (``"a folder, not a
    file"``, ``"a FIFO (named pipe), not a file"``, …); None for a regular file, or for nothing at all.

    Example:
        >>> import tempfile
        >>> not_a_file(Path(tempfile.mkdtemp())), not_a_file(Path(tempfile.mkdtemp()) / "none")
        ('a folder, not a file', None)
    """
    if path.is_symlink() and not path.exists():
        return f"a symbolic link to {os.readlink(path)}, which does not exist"
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return None
    if stat.S_ISREG(mode):
        return None
    kinds = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
             (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))
    return next((f"{what}, not a file" for test, what in kinds if test(mode)), "not a regular file")


def require_regular(path: Path, what: str, subject: str | None = None) -> None:
    """A :class:`DatasetError` when ``path`` exists but is no regular file (``what`` names it)."""
    problem = not_a_file(path)
    if problem is not None:
        raise DatasetError(f"{what} is {problem}", subject, path)


def find_frames(folder: Path, names: Iterable[str], extensions: Iterable[str], subject: str) -> dict[str, Path]:
    """Frame name → its file in ``folder`` (``X.png``, ``X.PNG``, ``X.tiff``, …: the suffix's case
    does not matter, the name's does).

    Raises:
        DatasetError: a frame stored twice, or whose path is not a regular file.
    """
    wanted, extensions = set(names), {e.lower() for e in extensions}
    hits: dict[str, list[Path]] = {}
    for p in sorted(folder.iterdir()):
        if p.stem in wanted and p.suffix.lower() in extensions:
            hits.setdefault(p.stem, []).append(p)
    for name, paths in hits.items():
        if len(paths) > 1:
            raise DatasetError(f"frame {name!r} is stored twice: {', '.join(p.name for p in paths)}", subject, folder)
        require_regular(paths[0], f"frame {paths[0].name}", subject)
    return {name: hits[name][0] for name in names if name in hits}


def nfc(name: str) -> str:
    """``name`` in Unicode normal form C (how most systems write it; macOS folders are often NFD)."""
    return unicodedata.normalize("NFC", name)


def subject_folders(root: Path) -> dict[str, Path]:
    """The subject folders of a dataset, by their name in normal form C (hidden ones left out).

    Raises:
        DatasetError: two folders whose names differ only in their Unicode normalization.
    """
    folders: dict[str, Path] = {}
    for p in sorted(root.iterdir()):
        if p.name.startswith(".") or not p.is_dir():
            continue
        key = nfc(p.name)
        if key in folders:
            raise DatasetError(f"folders {folders[key].name!r} and {p.name!r} differ only in their Unicode "
                               "normalization (NFC, NFD); keep one", file=root)
        folders[key] = p
    return folders


def missing_subjects_csv(root: Path, name: str | None = None) -> DatasetError:
    """The error for a folder without ``subjects.csv``; a folder of datasets (a cohort folder) is
    told which of its folders are datasets, and ``name`` (e.g. ``--data``) which to pass them to."""
    inside = sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")
                    and (p / "subjects.csv").is_file()) if root.is_dir() else []
    if not inside:
        problem = "missing subjects.csv (not a capture dataset folder)"
    else:
        listed = ", ".join(inside[:5]) + (f" and {len(inside) - 5} more" if len(inside) > 5 else "")
        problem = (f"missing subjects.csv: this folder holds datasets ({listed}); pass one of them, e.g. "
                   f"{name + ' ' if name else ''}{root / inside[0]}")
    return DatasetError(f"{name}: {root}: {problem}") if name else DatasetError(problem, file=root)
