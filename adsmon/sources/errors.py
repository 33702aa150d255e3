"""The one error a source raises: a single line naming the file or link and what was wrong."""


class SourceError(Exception):
    """A file or link adsmon cannot read (``str(error)`` is one line)."""
