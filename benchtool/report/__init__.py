"""Plots, HTML and Markdown reports, campaign tables."""
