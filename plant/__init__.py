"""The physics: LTI plants, exact fractional-delay discretisation, the
event-driven simulator, delay sequences, ARX structures and RLS."""

from jitterloop.plant.arx import ArxStructure, arx_model
from jitterloop.plant.delays import DELAY_PROFILES, DelayProfile, delay_profile
from jitterloop.plant.discretize import DelayedDiscretization, delayed_arx_polynomials, discretize, zoh_step
from jitterloop.plant.lti import PRESETS, LtiPlant, PlantPreset, plant_from_tf, preset
from jitterloop.plant.rls import RlsState, rls_init, rls_update
from jitterloop.plant.simulator import PlantSimulator, PlantState

__all__ = [
    "LtiPlant", "PlantPreset", "PRESETS", "plant_from_tf", "preset",
    "DelayedDiscretization", "discretize", "delayed_arx_polynomials", "zoh_step",
    "PlantSimulator", "PlantState",
    "DelayProfile", "DELAY_PROFILES", "delay_profile",
    "ArxStructure", "arx_model",
    "RlsState", "rls_init", "rls_update",
]
