"""Shared catalogue of closed loops: every test that loops over it covers each new component."""

from __future__ import annotations

import numpy as np
import pytest

import fuzzydob
from fuzzydob import (
    AdaptiveFuzzyController,
    ClosedLoop,
    ConstantGainObserver,
    FilteredError,
    FuzzyBasis,
    LinearPlant,
    NoObserver,
    SetInvarianceObserver,
    SinusoidalDisturbance,
    SinusoidReference,
    StateGainObserver,
)


def smooth_loop(observer, n: int = 2, Gamma=1.5, basis: str = "diagonal") -> ClosedLoop:
    """A linear plant with a smooth sinusoidal disturbance: everything is C-infinity."""
    return ClosedLoop(
        plant=LinearPlant(a=tuple(-0.5 - 0.1 * i for i in range(n)), b=1.2, a0=0.1),
        disturbance=SinusoidalDisturbance(amplitude=0.8, omega=0.7, phase=0.3),
        observer=observer,
        x0=tuple(0.3 * (i + 1) for i in range(n)),
        controller=AdaptiveFuzzyController(c1=2.0, gamma=1.0, Gamma=Gamma),
        filtered_error=FilteredError.from_q(1.5, n),
        reference=SinusoidReference(),
        basis=FuzzyBasis(rules=basis),
    )


def _catalogue() -> dict[str, ClosedLoop]:
    loops = {}
    for ex in (1, 2):
        for obs in fuzzydob.OBSERVERS:
            for basis in ("diagonal", "grid"):
                loops[f"ex{ex}-{obs}-{basis}"] = fuzzydob.paper_example(ex, observer=obs, basis=basis)
    loops["smooth-n1-set-invariance"] = smooth_loop(SetInvarianceObserver(c2=4.0), n=1)
    loops["smooth-n4-state-gain"] = smooth_loop(StateGainObserver(k0=3.0), n=4)
    rng = np.random.default_rng(1)
    A = rng.normal(size=(5, 5))
    loops["smooth-n2-matrix-Gamma"] = smooth_loop(ConstantGainObserver(L=3.0), n=2, Gamma=A @ A.T + 5 * np.eye(5))
    loops["case1-dead-zone-n3"] = ClosedLoop(
        plant=fuzzydob.Example1Plant(),
        disturbance=fuzzydob.remark2_case1(m_l=0.5, a0=0.3, b0=0.4),
        observer=StateGainObserver(k0=5.0),
        x0=(0.5, 1.0, 0.5),
        controller=AdaptiveFuzzyController(c1=3.5, gamma=1.5, Gamma=1.5),
        filtered_error=FilteredError((1.0, 1.5)),
    )
    loops["case2-jump-n2-none"] = ClosedLoop(
        plant=LinearPlant(a=(-1.0, -1.0), b=1.0),
        disturbance=fuzzydob.remark2_case2(m_p=0.4, a0=0.2),
        observer=NoObserver(),
        x0=(0.2, 0.0),
        controller=AdaptiveFuzzyController(c1=2.0, gamma=1.0, Gamma=1.0),
        filtered_error=FilteredError((1.0,)),
    )
    return loops


CATALOGUE = _catalogue()


def random_state(loop: ClosedLoop, rng: np.random.Generator, scale: float = 1.5) -> np.ndarray:
    return rng.normal(scale=scale, size=loop.initial_state().size)


def _with_differentiator() -> dict[str, ClosedLoop]:
    from fuzzydob import LevantDifferentiator

    loops = {
        "ex1-state-gain-levant-implicit": fuzzydob.paper_example(1, "state-gain", kdot="levant"),
        "ex2-state-gain-levant-explicit": fuzzydob.ClosedLoop(**{
            **fuzzydob.paper_example(2).__dict__,
            "observer": StateGainObserver(k0=7.5, kdot=LevantDifferentiator(L=10.0, method="explicit")),
        }),
    }
    # n = 1: phi depends on x_n, so only the differentiator can give k_dot
    base = smooth_loop(StateGainObserver(k0=2.0, kdot=LevantDifferentiator(L=20.0)), n=1)
    loops["n1-state-gain-levant"] = ClosedLoop(**{**base.__dict__, "disturbance": fuzzydob.remark2_case2(m_p=0.5, a0=0.3)})
    return loops


CATALOGUE.update(_with_differentiator())
CATALOGUE["ex2-sampled-noisy"] = ClosedLoop(**{
    **fuzzydob.paper_example(2, "state-gain", kdot="levant").__dict__,
    "measurement": fuzzydob.Measurement(sample_time=0.005, noise_std=(0.001, 0.002), seed=5),
})

# output feedback: a high-gain state observer, continuous and on noisy samples of y
CATALOGUE["ex2-high-gain-saturated-full-model"] = ClosedLoop(**{
    **fuzzydob.paper_example(2, "state-gain").__dict__,
    "state_observer": fuzzydob.HighGainObserver(epsilon=0.05, saturation=(1.1, 0.9), model="full", x_hat0=(0.1, -0.2)),
})
CATALOGUE["ex1-high-gain-sampled"] = ClosedLoop(**{
    **fuzzydob.paper_example(1, "set-invariance").__dict__,
    "state_observer": fuzzydob.HighGainObserver(epsilon=0.1, alphas=(3.0, 3.5, 1.2)),
    "measurement": fuzzydob.Measurement(sample_time=0.005, noise_std=0.001, seed=3),
})

CATALOGUE["ex1-eso"] = fuzzydob.paper_example(1, "eso")
CATALOGUE["ex1-eso-sampled"] = ClosedLoop(**{
    **fuzzydob.paper_example(1, "eso").__dict__,
    "measurement": fuzzydob.Measurement(sample_time=0.005, noise_std=0.002, seed=6),
})
CATALOGUE["ex2-eso-measured-states-with-high-gain-none-model"] = ClosedLoop(**{
    **fuzzydob.paper_example(2, "eso").__dict__,
    "observer": fuzzydob.ExtendedStateObserver(omega_o=9.0, n=2, states="measured"),
    "state_observer": fuzzydob.HighGainObserver(epsilon=0.08, model="none", saturation=1.5),
})
CATALOGUE["ex2-eso-measured-states-sampled"] = ClosedLoop(**{
    **fuzzydob.paper_example(2, "eso").__dict__,
    "observer": fuzzydob.ExtendedStateObserver(omega_o=12.0, n=2, states="measured", z0=(0.4, 0.1, -0.3)),
    "measurement": fuzzydob.Measurement(sample_time=0.005, noise_std=0.001, seed=4),
})


#: The whole loops that the compiled-against-numpy checks of whole right-hand sides run on: between
#: them they set every flag of the template (``engine/codegen.py`` ``_constants``: MEASURED,
#: DISCRETE, STATE_OBSERVER, OBS_ESTIMATE, READS_OUTPUT, FUZZY both ways, ESTIMATED, STATE_GAIN) and
#: have guards of the disturbance and of a state observer, or none (test_adaptive checks that they
#: cover what the catalogue sets).  The guards of a plant and of a reference, and held rates, come
#: from expression loops in test_adaptive.  Each component's kernels are checked against their
#: numpy twins on every catalogue entry, without compiling its whole loop (test_compiled, and
#: test_adaptive for the guards and held kernels), on the kernels of :func:`engine_kernels`.
FULL_LOOPS = ("ex2-high-gain-saturated-full-model", "ex2-eso-measured-states-sampled", "ex1-eso",
              "ex2-sampled-noisy", "smooth-n2-matrix-Gamma")


def by_structure(name: str):
    """``pytest.param(name)`` in the xdist group of its structure: the tests that compile one
    loop run on one worker, which compiles it once (``--dist loadgroup``)."""
    return pytest.param(name, marks=pytest.mark.xdist_group(name), id=name)


@pytest.fixture(params=[by_structure(name) for name in sorted(CATALOGUE)])
def any_loop(request) -> ClosedLoop:
    return CATALOGUE[request.param]


@pytest.fixture(params=[by_structure(name) for name in FULL_LOOPS])
def full_loop(request) -> ClosedLoop:
    return CATALOGUE[request.param]


def engine_kernels(loop) -> dict:
    """The kernels of ``loop`` by role, as the engine compiles them: ``codegen.structure``, and
    each is the very function that the loop's generated right-hand side imports and whose
    source it pastes in (the module is written and imported here; nothing is compiled).  So a
    kernel checked alone against its numpy twin is the code the whole loop runs."""
    from fuzzydob.engine import codegen
    from fuzzydob.system.base import Sized

    kernels = codegen.structure(loop)
    module = codegen.load(loop)
    for role, k in kernels.items():
        imported = getattr(module, f"_{role}_sized") if isinstance(k, Sized) else getattr(module, role)
        assert imported is (k.kernel if isinstance(k, Sized) else k), role
    return kernels
