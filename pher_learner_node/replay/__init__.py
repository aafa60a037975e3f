"""Replay: episode ring buffer, sum tree, prioritized samplers and hindsight relabelling."""
