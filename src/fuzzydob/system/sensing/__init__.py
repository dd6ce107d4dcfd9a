"""What the controller sees: the exact state (the paper's setting, no component), held, noisy
samples of it (:class:`~fuzzydob.system.sensing.sampled.Measurement`), or an estimate from the
output alone (:class:`~fuzzydob.system.sensing.high_gain.HighGainObserver`)."""
