"""Synchronise, align and score a VO trajectory against a 1 Hz GPS log."""

from __future__ import annotations

from geovo.errors import GeovoError


def main() -> None:
    raise GeovoError("evaluate: under construction")
