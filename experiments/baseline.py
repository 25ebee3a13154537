"""An older commit's ``torchskin`` beside this checkout's, in one process: the benchmarks' baseline.

``old_package(ref, into)`` unpacks ``torchskin/`` of commit ``ref`` out of git; ``package(root)`` imports
the package from there for a block (``None``: this checkout's) and puts this checkout's back after it.
"""
from __future__ import annotations

import contextlib
import importlib
import io
import subprocess
import sys
import tarfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# the code before the fitting engine was shared with the layer, the kernels sped up and the study's
# results and protocol reworked: the baseline the benchmarks' old sections run by default
OLD = "855592f"


def old_package(ref: str, into: Path) -> Path:
    """``torchskin/`` of commit ``ref`` unpacked under ``into``; a one-line error when git cannot give it."""
    try:
        tar = subprocess.run(["git", "-C", str(REPO), "archive", ref, "torchskin"], check=True,
                             capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SystemExit(f"--old: git cannot give torchskin/ at {ref!r}: "
                         f"{getattr(exc, 'stderr', b'').decode().strip() or exc}") from None
    with tarfile.open(fileobj=io.BytesIO(tar)) as archive:
        archive.extractall(into, filter="data")
    return into


def _ours() -> dict:
    return {k: sys.modules.pop(k) for k in list(sys.modules) if k == "torchskin" or k.startswith("torchskin.")}


@contextlib.contextmanager
def package(root: Path | None):
    """``torchskin`` imported from ``root`` (None: this checkout's) for the block, this checkout's after."""
    if root is None:
        yield importlib.import_module("torchskin")
        return
    mine = _ours()
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module("torchskin")
    finally:
        sys.path.remove(str(root))
        _ours()
        sys.modules.update(mine)
