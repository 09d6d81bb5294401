"""Grids of runs, results on disk, reports and figures."""
