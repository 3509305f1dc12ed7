"""CSM linescan camera model of OHRC images: ISD loading, image <-> ground geometry."""

from pipeline.camera.adjustment import Adjustment
from pipeline.camera.isd import Isd, check_isd_matches_label, find_isd, load_isd
from pipeline.camera.linescan import LinescanCamera

__all__ = ["Adjustment", "Isd", "LinescanCamera", "check_isd_matches_label", "find_isd", "load_isd"]
