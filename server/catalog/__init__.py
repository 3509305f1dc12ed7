"""The catalog: ingest of archives and downloads (``ingest``, ``unpack``, ``stamps``,
``product_camera``: cameras built at ingest), product checks (``checks``), browse image
pyramids and their tiles (``browse``, ``tiling``), and stereo pairs (``pairs``: the pair
table kept up to date; ``pair_listing``: its pages; ``pair_geometry``: windows on a pair's
images). See docs/architecture.md, Layers."""
