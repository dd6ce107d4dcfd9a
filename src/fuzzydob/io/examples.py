"""The paper's examples as experiment data: the files shipped in ``fuzzydob/experiments``."""

from __future__ import annotations

from .. import paper
from . import config


def example_data(example: int, observer: str | None = None, kdot: str | None = None) -> dict:
    """The shipped experiment file of Example ``example`` as data, with another observer if asked.

    ``run --example`` and :func:`reproduce` both build the paper's loops from it, so they share
    their compiled structures (the built-in :func:`~fuzzydob.paper.paper_example` agrees with it
    to rounding: ``docs/experiments.md``).
    """
    data = config.read(paper.experiment_file(example))
    if observer is not None or kdot is not None:
        data["observer"] = config.component_to_dict(paper.observer_for(example, observer or "state-gain", kdot or "exact"))
    return data
