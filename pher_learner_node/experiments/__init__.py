"""Experiment grids over replay modes x seeds, their aggregation (median, interquartile band,
steps-to-threshold, area under the curve), figures and tables. ROS-free; used by
``scripts/compare.py``."""
