"""Product files and rasters: PDS4 and ISIS PVL labels into one typed record (``label``),
images read by windows (``image``), the PDS4 and IMG writers, an archive download's layout
(``download``), one product opened for processing (``product``: label, image and camera),
rasters (``raster``: one grid type, COG writing, hillshade, slope) and reference DTMs
(``dtm``). See docs/architecture.md, Layers."""
