"""The thesis's two studies: measured materials (chapter 3, :mod:`.curet`) and facial age (chapter 5, :mod:`.age`)."""

__all__ = ["age", "curet", "thesis"]
