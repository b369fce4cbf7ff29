"""Path planning: the VFF family on a certainty grid, and the baselines.

Every planner's name is known on import (``planner_names()``); build one with
``make_planner(spec)``, which imports that planner's module on first use. The planner classes
are attributes of this package too, each imported when first looked up.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from agents.planning.base import (
    COMPONENT_KEYS,
    PLANNER_MODULES,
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

if TYPE_CHECKING:
    from agents.planning.apf import Apf
    from agents.planning.dwa import Dwa
    from agents.planning.mpc import Mpc
    from agents.planning.orca import Orca
    from agents.planning.vff import Vff
    from agents.planning.vff_90 import Vff90
    from agents.planning.vff_com import VffCenterOfMass
    from agents.planning.vff_com_aux import VffCenterOfMassAux
    from agents.planning.vfh_plus import VfhPlus
    from agents.planning.vfh_plus_d import VfhPlusD

_CLASSES = {
    "Apf": "agents.planning.apf",
    "Dwa": "agents.planning.dwa",
    "Mpc": "agents.planning.mpc",
    "Orca": "agents.planning.orca",
    "Vff": "agents.planning.vff",
    "Vff90": "agents.planning.vff_90",
    "VffCenterOfMass": "agents.planning.vff_com",
    "VffCenterOfMassAux": "agents.planning.vff_com_aux",
    "VfhPlus": "agents.planning.vfh_plus",
    "VfhPlusD": "agents.planning.vfh_plus_d",
}


def __getattr__(name: str) -> object:
    """A planner class, its module imported on first look-up (PEP 562)."""
    if name not in _CLASSES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_CLASSES[name]), name)


__all__ = [
    "COMPONENT_KEYS",
    "PLANNER_MODULES",
    "Apf",
    "Component",
    "Dwa",
    "KnownMap",
    "Mpc",
    "Orca",
    "Plan",
    "Planner",
    "PlannerParams",
    "PlannerView",
    "Vff",
    "Vff90",
    "VffCenterOfMass",
    "VffCenterOfMassAux",
    "VfhPlus",
    "VfhPlusD",
    "danger",
    "make_planner",
    "planner_class",
    "planner_names",
    "register",
]
