"""Model learning: LWPR and the forward model built on it."""
