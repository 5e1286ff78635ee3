"""The errors of the bag code."""

from __future__ import annotations

from sioc_core.errors import SiocError

__all__ = ['BagError', 'BagWriteError']


class BagError(SiocError):
    """A bag cannot be read or written, or does not hold what the problem needs."""


class BagWriteError(BagError):
    """Writing a bag failed (a full disk); what was written before is kept."""
