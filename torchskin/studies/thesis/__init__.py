"""The thesis's published tables, transcribed: chapter 3 (:mod:`.curet_tables`) and chapter 5 (:mod:`.age_tables`)."""

__all__ = ["age_tables", "curet_tables"]
