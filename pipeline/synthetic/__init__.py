"""Synthetic OHRC archives with known truth, written in the real product formats."""
