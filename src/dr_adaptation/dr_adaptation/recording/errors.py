"""The one error of the recording subpackage."""

from __future__ import annotations


class BagError(ValueError):
    """A bag cannot be written or read, or lacks what a tool needs (the text says what)."""
