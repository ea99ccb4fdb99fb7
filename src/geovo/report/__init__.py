"""Figures (matplotlib, Agg) and self-contained HTML reports; the only layer that draws."""
