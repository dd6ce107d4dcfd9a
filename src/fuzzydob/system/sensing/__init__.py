"""What the controller sees: the exact state (the paper's setting, no component) or held,
noisy samples of it (:class:`~fuzzydob.system.sensing.sampled.Measurement`)."""
