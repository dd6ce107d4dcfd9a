"""fuzzydob: disturbance-observer-based adaptive fuzzy control with non-smooth disturbances.

Implements Lv, Baldi and Liu, "The non-smoothness problem in disturbance observer design: a
set-invariance-based adaptive fuzzy control method", IEEE Trans. Fuzzy Systems 27(3), 2019.
"""

from ._version import __version__

from .closed_loop import ClosedLoop
from .layout import SIGNALS
from .system.actuator import Actuator
from .system.controller import AdaptiveFuzzyController
from .system.differentiators import LevantDifferentiator
from .system.disturbances import DeadZoneDisturbance, JumpDisturbance, SinusoidalDisturbance, TrigTerm
from .authoring.expressions import ExpressionDisturbance, ExpressionPlant, ExpressionReference
from .system.filtered_error import FilteredError
from .authoring.functions import FunctionDisturbance, FunctionPlant
from .system.fuzzy import FuzzyBasis, gaussmf
from .front.interop import to_nlsys
from .io import config
from .system.sensing.high_gain import HighGainObserver, saturation_levels
from .system.sensing.sampled import Measurement
from .metrics import metrics
from .system.dob import OBSERVERS, ConstantGainObserver, ExtendedStateObserver, NoObserver, SetInvarianceObserver, StateGainObserver
from .paper import Airframe, example1_disturbance, example2_disturbance, paper_example, remark2_case1, remark2_case2
from .system.plants import Example1Plant, LinearPlant
from .system.references import SinusoidReference
from .result import Result, Status
from .simulate import Settings, simulate


def study(source, out=None, **options):
    """Run a sweep or Monte Carlo study and return its table (a pandas DataFrame).

    ``source``: a study file, its tables as a dict, or a :class:`fuzzydob.studies.Study`; the
    options are those of :func:`fuzzydob.studies.study` (``workers``, ``scheduler``, ``chunk``,
    ``restart``...).  See ``docs/studies.md``."""
    from .studies import study as run_study

    return run_study(source, out, **options)


def controller(loop_or_config, sample_time=None, dt=None, method="rk4", **options):
    """The discrete-time controller of a closed loop: ``u = ctl.step(t, y)`` at each sample
    (:class:`fuzzydob.discrete.DiscreteController`, ``docs/deployment.md``).

    ``loop_or_config``: a :class:`ClosedLoop`, an experiment file's path, or its tables as a dict
    (its ``measurement.sample_time`` is the default ``sample_time``); the other arguments as
    :func:`fuzzydob.discrete.controller`."""
    from .discrete import controller as make

    loop = loop_or_config
    if not isinstance(loop, ClosedLoop):
        data = config.read(loop) if not isinstance(loop, dict) else loop
        loop, _ = config.from_dict(data)
    return make(loop, sample_time, dt, method, **options)


make_step = controller


def tune(source, out=None, **options):
    """Tune gains (least objective under constraints on metrics) and return a
    :class:`fuzzydob.tuning.TuneResult`; options as :func:`fuzzydob.tuning.tune`.  See
    ``docs/tuning.md``."""
    from .tuning import tune as run_tune

    return run_tune(source, out, **options)

__all__ = [
    "SIGNALS",
    "OBSERVERS",
    "Actuator",
    "AdaptiveFuzzyController",
    "Airframe",
    "ClosedLoop",
    "ConstantGainObserver",
    "DeadZoneDisturbance",
    "Example1Plant",
    "ExtendedStateObserver",
    "ExpressionDisturbance",
    "ExpressionPlant",
    "ExpressionReference",
    "FilteredError",
    "FunctionDisturbance",
    "FunctionPlant",
    "FuzzyBasis",
    "HighGainObserver",
    "JumpDisturbance",
    "LevantDifferentiator",
    "LinearPlant",
    "Measurement",
    "NoObserver",
    "Result",
    "SetInvarianceObserver",
    "Settings",
    "SinusoidReference",
    "SinusoidalDisturbance",
    "StateGainObserver",
    "Status",
    "controller",
    "make_step",
    "TrigTerm",
    "gaussmf",
    "metrics",
    "example1_disturbance",
    "example2_disturbance",
    "paper_example",
    "remark2_case1",
    "remark2_case2",
    "saturation_levels",
    "simulate",
    "study",
    "to_nlsys",
    "tune",
]
