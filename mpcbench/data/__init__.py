"""Shipped data: problems/ and solvers/ are mapped here by setuptools."""
