"""OHRC DEM Studio processing pipeline: products, cameras, stereo stages, synthetic archives.

This package never imports ``server``.
"""
