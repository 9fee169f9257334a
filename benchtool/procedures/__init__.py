"""Experiments as plans (dry-runnable lists of steps) and the safety guard that stops motors."""
