"""fuzzydob: disturbance-observer-based adaptive fuzzy control with non-smooth disturbances.

Implements Lv, Baldi and Liu, "The non-smoothness problem in disturbance observer design: a
set-invariance-based adaptive fuzzy control method", IEEE Trans. Fuzzy Systems 27(3), 2019.
"""

from ._version import __version__

from .closed_loop import SIGNALS, ClosedLoop
from .system.controller import AdaptiveFuzzyController
from .system.differentiators import LevantDifferentiator
from .system.disturbances import DeadZoneDisturbance, JumpDisturbance, SinusoidalDisturbance, TrigTerm
from .authoring.expressions import ExpressionDisturbance, ExpressionPlant, ExpressionReference
from .system.filtered_error import FilteredError
from .authoring.functions import FunctionDisturbance, FunctionPlant
from .system.fuzzy import FuzzyBasis, gaussmf
from .front.interop import to_nlsys
from .io import config
from .system.sensing.sampled import Measurement
from .metrics import metrics
from .system.dob import OBSERVERS, ConstantGainObserver, NoObserver, SetInvarianceObserver, StateGainObserver
from .paper import Airframe, example1_disturbance, example2_disturbance, paper_example, remark2_case1, remark2_case2
from .system.plants import Example1Plant, LinearPlant
from .system.references import SinusoidReference
from .result import Result, Status
from .simulate import Settings, simulate

__all__ = [
    "SIGNALS",
    "OBSERVERS",
    "AdaptiveFuzzyController",
    "Airframe",
    "ClosedLoop",
    "ConstantGainObserver",
    "DeadZoneDisturbance",
    "Example1Plant",
    "ExpressionDisturbance",
    "ExpressionPlant",
    "ExpressionReference",
    "FilteredError",
    "FunctionDisturbance",
    "FunctionPlant",
    "FuzzyBasis",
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
    "TrigTerm",
    "gaussmf",
    "metrics",
    "example1_disturbance",
    "example2_disturbance",
    "paper_example",
    "remark2_case1",
    "remark2_case2",
    "simulate",
    "to_nlsys",
]
