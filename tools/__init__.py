"""Tools around the package: USD authoring, profiling, plots."""
