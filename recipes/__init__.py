"""Shipped recipes (YAML); installed as ``blindkit.recipes``. See ``blindkit recipe list``."""
