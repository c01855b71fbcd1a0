"""fdrender's version: what every output file and cache entry records."""

__version__ = "0.1.0"
