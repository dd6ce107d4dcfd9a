"""The mathematics of the paper, one concept per module: the plant (1), the disturbance (2), the
reference (Assumption 2), the fuzzy basis (6), the filtered error (3), (4), (7), the controller
(8)-(9), the disturbance observers (``dob/``), the sliding-mode differentiator (Remark 5) and
what the controller measures (``sensing/``).  Each module holds the frozen dataclasses, their
plain numpy evaluation and, beside it, the compiled kernel of the same equation."""
