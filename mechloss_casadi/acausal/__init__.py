"""Small acausal (Modelica-style) core: components with ports and equations, systems, CasADi translation."""

from .component import Component
from .ports import Flange, FluidPort, Port, connect
from .system import ROOTFINDER_CLASSES, NlpPieces, System, rootfinder_calls

__all__ = ["ROOTFINDER_CLASSES", "Component", "Flange", "FluidPort", "NlpPieces", "Port", "System", "connect",
           "rootfinder_calls"]
