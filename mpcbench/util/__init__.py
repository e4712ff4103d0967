"""Plumbing shared by every stage: atomic file writes, machine and version facts, figures."""
