"""The manifest an output folder holds: the command that wrote it, the torchskin version and the
files it wrote. A folder is a previous output only where its manifest says so, and only the files
it lists are ever replaced or removed (:func:`torchskin.io.staged_output`)."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

MANIFEST = ".torchskin-output.json"


@dataclass(frozen=True)
class Manifest:
    """``files``: paths relative to the folder (``/``-separated), without the manifest itself."""

    command: str | None
    version: str
    files: frozenset[str]


def manifest_text(command: str | None, files) -> str:
    """The manifest of ``files`` written by ``command``, as JSON text.

    Example:
        >>> print(manifest_text("torchskin align", ["report.md"]))  # doctest: +ELLIPSIS
        {"command": "torchskin align", "torchskin": "...", "files": ["report.md"]}
    """
    from . import __version__

    return json.dumps({"command": command, "torchskin": __version__, "files": sorted(files)}) + "\n"


def _relative(name) -> bool:
    parts = PurePosixPath(name).parts if isinstance(name, str) and name else ()
    return bool(parts) and not PurePosixPath(name).is_absolute() and all(p not in (".", "..") for p in parts) \
        and name == "/".join(parts) and name != MANIFEST


def read_manifest(folder: Path) -> Manifest | None:
    """``folder``'s manifest; None where it has none.

    Raises:
        ValueError: the manifest cannot be read or is not one this module writes (the reason).
    """
    path = folder / MANIFEST
    if not os.path.lexists(path):
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{MANIFEST} cannot be read ({' '.join(str(exc).split())})") from None
    files = data.get("files") if isinstance(data, dict) else None
    if not (isinstance(files, list) and all(_relative(f) for f in files) and isinstance(data.get("torchskin"), str)
            and isinstance(data.get("command"), (str, type(None)))):
        raise ValueError(f"{MANIFEST} is not a torchskin output manifest")
    return Manifest(data["command"], data["torchskin"], frozenset(files))


def _raise(exc: OSError):
    raise exc


def _walk(folder: Path):
    """(relative folder, subfolders, files) under ``folder``, top-down; a link is a file, never followed."""
    for root, dirs, names in os.walk(folder, onerror=_raise):
        rel = Path(root).relative_to(folder).as_posix()
        rel = "" if rel == "." else rel + "/"
        links = [d for d in dirs if os.path.islink(os.path.join(root, d))]
        dirs[:] = [d for d in dirs if d not in links]
        yield rel, dirs, names + links


def listed_files(folder: Path) -> tuple[list[str], list[str]]:
    """The files (links included) and the folders under ``folder``, relative, sorted; not the manifest."""
    files, dirs = [], []
    for rel, subdirs, names in _walk(folder):
        files += [rel + n for n in names if rel + n != MANIFEST]
        dirs += [rel + d for d in subdirs]
    return sorted(files), sorted(dirs)


def holds_only(folder: Path, files: frozenset[str]) -> bool:
    """Whether ``folder`` holds nothing but ``files``, their folders and the manifest."""
    parents = {str(p) for f in files for p in PurePosixPath(f).parents if str(p) != "."}
    for rel, subdirs, names in _walk(folder):
        if any(rel + n not in files and rel + n != MANIFEST for n in names):
            return False
        if any(rel + d not in parents for d in subdirs):
            return False
    return True


def _through_link(folder: Path, name: str) -> str | None:
    """The first folder on ``name``'s way inside ``folder`` that is a link or not a folder (None: none)."""
    parts = PurePosixPath(name).parts
    for i in range(1, len(parts)):
        sub = "/".join(parts[:i])
        if os.path.islink(folder / sub) or (os.path.lexists(folder / sub) and not (folder / sub).is_dir()):
            return sub
    return None


def clashes(folder: Path, new, previous: frozenset[str]) -> list[str]:
    """The paths in ``folder`` that writing ``new`` files there would replace although ``previous``
    (the files a previous output lists) does not hold them: a user's files, folders or links."""
    found = set()
    for name in new:
        blocking = _through_link(folder, name)
        if blocking is not None:
            if blocking not in previous:
                found.add(blocking)
        elif name != MANIFEST and os.path.lexists(folder / name) and (
                name not in previous or (folder / name).is_dir() and not (folder / name).is_symlink()):
            found.add(name)
    return sorted(found)


def _remove_empty_folders(folder: Path, top: Path) -> None:
    while folder != top:
        try:
            folder.rmdir()
        except OSError:
            return
        folder = folder.parent


def merge(staging: Path, final: Path, new: list[str], dirs: list[str], previous: frozenset[str]) -> None:
    """Move ``new`` (and ``dirs``) from ``staging`` into ``final``, after removing the ``previous``
    files that ``new`` does not hold; nothing else in ``final`` is touched. ``clashes`` first."""
    for name in sorted(previous - set(new)):
        path = final / name
        if _through_link(final, name) is None and os.path.lexists(path) and (path.is_symlink() or not path.is_dir()):
            path.unlink()
            _remove_empty_folders(path.parent, final)
    for name in dirs:
        (final / name).mkdir(parents=True, exist_ok=True)
    for name in sorted(new, key=lambda n: n == MANIFEST):      # the manifest last
        (final / name).parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging / name, final / name)
