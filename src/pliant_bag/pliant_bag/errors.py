"""The one error the bag tools raise for a bag they cannot read, write, convert or recover."""

from __future__ import annotations

from pliant_core.errors import PliantError


class BagError(PliantError, ValueError):
    """A bag cannot be read, written or recovered; the message says why."""


class BagUnsupported(BagError):
    """A whole bag in a form these tools cannot read (serialization format, storage plugin,
    compression): its metadata can still be shown."""
