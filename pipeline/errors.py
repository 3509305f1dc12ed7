"""The project's own error types: every failure on bad input raises one of these.

Each message says which file or value is wrong and what to do about it.
"""


class OhrcError(Exception):
    """Base class of every error raised on bad input by the pipeline."""


class LabelError(OhrcError):
    """A product label (PDS4 XML or ISIS cube label) is malformed or not an OHRC label."""


class ImageError(OhrcError):
    """An image file is missing, truncated, or disagrees with its label."""


class CameraError(OhrcError):
    """A camera file (CSM ISD) is malformed, of the wrong model, or of another image."""


class DtmError(OhrcError):
    """A reference DTM is unreadable or lacks what the pipeline needs (CRS, transform)."""


class GeometryError(OhrcError):
    """A geometric computation has no answer: a ray misses the Moon, a point is not seen."""


class AncillaryError(OhrcError):
    """An ancillary file of a download (the geometry lattice, ...) is malformed."""
