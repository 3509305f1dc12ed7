"""Coregistration of a DEM onto a reference DTM: steps with ``fit`` and ``apply``,
composed by addition as in xDEM (``steps``: the DEM in memory, vertical shift, ICP;
``coarse_search``: the coarse horizontal search). See docs/architecture.md, Layers."""
