"""Runs of frames: scene files with header defaults, the spectrum from cache or computed, orbits, clusters."""
