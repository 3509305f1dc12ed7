"""The dense matchers (``dense.dense_disparity`` dispatches to the NCC sweep ``ncc``
searched coarse to fine by ``pyramid``, MGM ``mgm``, or OpenCV's SGBM, with the sub-pixel
step ``subpixel``) and the shadow-edge filter (``shadow_edges``). See docs/architecture.md,
Layers."""
