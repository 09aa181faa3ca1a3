"""Analyses of learned rewards and abstractions."""
