"""The thesis's published tables, transcribed: chapter 3 (:mod:`.curet_tables`), chapter 4's alignment
Tables 4.9/4.10 with their reproduction (:mod:`.alignment_tables`) and chapter 5 (:mod:`.age_tables`)."""

__all__ = ["age_tables", "alignment_tables", "curet_tables"]
