"""Command line interface (``limbkin ...``)."""
