"""Visualisation: matplotlib figures (``plots``) and the meshcat scene (``meshcat``)."""
