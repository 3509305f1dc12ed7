"""The stages of the stereo chain, one module each (docs/architecture.md, Stages): crop,
match, bundle, stereo, triangulate, grid, align, offset, fill, mosaic, validate. Each is a
thin file-to-file wrapper (``run(context)``) with its parameters (``PARAMETERS``). What
several stages read or write is in shared modules, never borrowed from another stage:
``chips`` (the crop stage's chips and windows), ``cameras`` (the bundle stage's adjusted
cameras, disparities triangulated through them), ``dems`` (DEM rasters passed on, the
job's reference DTM) and ``voids`` (where a DEM's voids come from, for validate)."""
