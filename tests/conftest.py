import os
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]


def data_root() -> Path:
    return Path(os.environ.get("TORCHSKIN_DATA", REPO.parent / "shared" / "data"))


def require_data(*parts: str) -> Path:
    """Path to a file of the shared data, or skip naming the missing file."""
    path = data_root().joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real data not found: {path} (set TORCHSKIN_DATA)")
    return path


DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
