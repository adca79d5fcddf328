"""policysearch: learning robot skills by policy search over movement primitives."""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("policysearch")
except _metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
