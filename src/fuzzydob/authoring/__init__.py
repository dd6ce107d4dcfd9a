"""Components of one's own: plants, disturbances and references written as expressions
(SymPy-parsed) or as plain Python functions (compiled with numba)."""
