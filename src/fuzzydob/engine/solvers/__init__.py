"""Solvers that integrate a generated right-hand side."""
