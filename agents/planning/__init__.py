"""Path planning: the VFF family on a certainty grid (ALGORITHMS.md §2).

Importing this package registers every planner; build one with ``make_planner(spec)``.
"""

from agents.planning.base import (
    COMPONENT_KEYS,
    Plan,
    Planner,
    PlannerParams,
    PlannerView,
    danger,
    make_planner,
    planner_class,
    planner_names,
    register,
)
from agents.planning.grid import Component, KnownMap
from agents.planning.vff import Vff
from agents.planning.vff_90 import Vff90
from agents.planning.vff_com import VffCenterOfMass
from agents.planning.vff_com_aux import VffCenterOfMassAux

__all__ = [
    "COMPONENT_KEYS",
    "Component",
    "KnownMap",
    "Plan",
    "Planner",
    "PlannerParams",
    "PlannerView",
    "Vff",
    "Vff90",
    "VffCenterOfMass",
    "VffCenterOfMassAux",
    "danger",
    "make_planner",
    "planner_class",
    "planner_names",
    "register",
]
