"""Geometry in the Moon's frames: geodesy (body-fixed, local stereographic frames), rigid
transforms, ray triangulation (``rays``), epipolar rectification (``rectify``), the
viewing geometry of a stereo pair (``viewing``), point gridding (``gridding``), profiles
and difference statistics. See docs/architecture.md, Layers and Conventions."""
