"""Thrust fit, step metrics, trigger counts, identification of J. Works from records alone."""
