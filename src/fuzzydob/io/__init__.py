"""Experiment files (TOML) to and from components."""
