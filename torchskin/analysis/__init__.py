"""Analyses built on fitted models: the chapter 3 comparison, renderings, tables."""
