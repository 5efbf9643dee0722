"""Simulation: the plant, the integrators and the closed-loop runner."""

from stack.sim.integrators import INTEGRATORS
from stack.sim.plant import Friction, JointEffects, Mismatch, Plant
from stack.sim.runner import simulate, time_grid

__all__ = ["INTEGRATORS", "Friction", "JointEffects", "Mismatch", "Plant", "simulate", "time_grid"]
