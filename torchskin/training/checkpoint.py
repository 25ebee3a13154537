"""Reading the checkpoint of a :class:`~torchskin.training.JointAgeModule` safely (weights only)."""
from __future__ import annotations

import io
import pickle
from pathlib import Path

import torch

from ..errors import InputError

LAYOUT_KEY = "joint_layout"
CHECKPOINT_KEYS = ("state_dict", "hyper_parameters", LAYOUT_KEY)


def read_checkpoint(path, name: str = "checkpoint") -> dict:
    """The checkpoint a :class:`JointAgeModule` was trained into, loaded weights-only (a pickle that
    would build other Python objects, and run their code, is refused), on the CPU.

    Raises:
        FileNotFoundError: no file at ``path`` (or a folder).
        InputError: naming ``name`` and ``path``: an empty file, a file that is no torch file (text,
            an image), a truncated one, a pickle of other objects, or a torch file without the keys
            of a ``torchskin train`` checkpoint (:data:`CHECKPOINT_KEYS`; a plain state dict has none).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{name}: {path}: " + ("is a folder, not a checkpoint file" if path.is_dir()
                                                     else "no such checkpoint file"))
    raw = path.read_bytes()
    if not raw:
        raise InputError(f"{name}: {path}: an empty file, not a checkpoint")
    if not raw.startswith((b"PK\x03\x04", b"\x80")):       # torch's zip format, or a bare pickle
        raise InputError(f"{name}: {path}: not a torch checkpoint (it starts with {raw[:8]!r}); expected a "
                         "checkpoint file torchskin train wrote")
    try:
        checkpoint = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Weights only load failed" not in str(exc):
            raise InputError(f"{name}: {path}: a damaged torch file ({' '.join(str(exc).split())[:120]})") from None
        raise InputError(f"{name}: {path}: refused: it holds Python objects other than tensors and plain values, "
                         "which a weights-only load does not build (their code could run); not a checkpoint of "
                         "torchskin train") from None
    except (RuntimeError, EOFError, KeyError, ValueError, OSError):
        raise InputError(f"{name}: {path}: a truncated or damaged torch file ({len(raw)} bytes); expected a "
                         "complete checkpoint file torchskin train wrote") from None
    missing = [k for k in CHECKPOINT_KEYS if not isinstance(checkpoint, dict) or k not in checkpoint]
    if missing:
        held = f"a {type(checkpoint).__name__}" if not isinstance(checkpoint, dict) else \
            f"keys {sorted(map(str, checkpoint))[:5]}"
        raise InputError(f"{name}: {path}: a torch file holding {held}, not a checkpoint of torchskin train "
                         f"(missing {', '.join(missing)}; a plain state dict is not enough)")
    return checkpoint
