"""The one exception the data readers raise for a file whose content is wrong.

It lives in :mod:`useek.io` (the bottom layer, so that every reader can raise it); this module
keeps the name where the data readers have always exported it.
"""

from useek.io import DataFormatError

__all__ = ["DataFormatError"]
