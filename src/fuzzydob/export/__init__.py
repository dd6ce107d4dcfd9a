"""The controller outside fuzzydob: standalone C (:mod:`.c`), printed from the engine's own
generated code (:mod:`.pyc`)."""
