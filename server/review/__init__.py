"""DEM review: the DEMs the application knows (job stages, mosaics, reference DTMs), their
map tiles and legends, elevation profiles, saved profiles, and the viser 3D view.

Every raster is read by windows or at a reduced resolution (GDAL overviews), never whole.
"""
