"""fuzzydob: disturbance-observer-based adaptive fuzzy control with non-smooth disturbances.

Implements Lv, Baldi and Liu, "The non-smoothness problem in disturbance observer design: a
set-invariance-based adaptive fuzzy control method", IEEE Trans. Fuzzy Systems 27(3), 2019.
"""

__version__ = "0.1.0"

from .closed_loop import SIGNALS, ClosedLoop
from .controller import AdaptiveFuzzyController
from .differentiators import LevantDifferentiator
from .disturbances import DeadZoneDisturbance, JumpDisturbance, SinusoidalDisturbance, TrigTerm
from .expressions import ExpressionDisturbance, ExpressionPlant, ExpressionReference
from .filtered_error import FilteredError
from .functions import FunctionDisturbance, FunctionPlant
from .fuzzy import FuzzyBasis, gaussmf
from .interop import to_nlsys
from .measurement import Measurement
from .metrics import metrics
from .observers import OBSERVERS, ConstantGainObserver, NoObserver, SetInvarianceObserver, StateGainObserver
from .paper import Airframe, example1_disturbance, example2_disturbance, paper_example, remark2_case1, remark2_case2
from .plants import Example1Plant, LinearPlant
from .references import SinusoidReference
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
