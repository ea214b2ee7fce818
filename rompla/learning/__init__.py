"""Model learning (paper section IV): LWPR, the forward models built on it, and the real
transitions both phases learn from."""
