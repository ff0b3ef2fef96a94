"""Acquisition sources behind one interface: `open_source(kind, **options)`.

Kinds: ``replay`` (recorded files), ``simulated`` (the offline model as a rig),
``mtx1054`` (Metrix MTX 1054 oscilloscope, SCPI), ``pocket_ae2`` (Mistras Pocket AE-2 via
its AEwin DTA file).
"""

from .base import (
    Block,
    ChannelSpec,
    G,
    Source,
    SourceConfigError,
    SourceConnectionError,
    SourceError,
    SourceFormatError,
)
from .registry import available_kinds, open_source, source_class

__all__ = [
    "G", "Block", "ChannelSpec", "Source", "SourceError", "SourceFormatError",
    "SourceConnectionError", "SourceConfigError", "open_source", "source_class",
    "available_kinds",
]
