"""A :class:`~fuzzydob.closed_loop.ClosedLoop` into machine code: code generation, the kernel
cache and the solvers.  It holds no mathematics: every equation lives in ``system/``."""
