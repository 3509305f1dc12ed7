"""The dense matchers' kernels: the NCC disparity sweep (``ncc``) and the shadow-edge
filter (``shadow_edges``). See docs/architecture.md, Layers."""
