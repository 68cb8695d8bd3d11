"""Sweeps: a grid of plan / size / train / run cells as Ray tasks into one tidy table
(:mod:`.spec` the sweep file, :mod:`.cells` what a cell runs, :mod:`.engine` Ray and the table,
:mod:`.figures` the standard figures)."""
