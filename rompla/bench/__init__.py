"""Benchmarks behind ``rompla bench``: each prints the figures an issue asks for, and
``--json``."""
