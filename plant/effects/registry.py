"""The effect vocabulary: effect classes by name.

An unknown name, or a parameter an effect does not have, raises
:class:`~jitterloop.plant.effects.base.EffectError` listing the valid ones.
"""

from __future__ import annotations

from jitterloop.plant.effects.absolute_output import AbsoluteOutput
from jitterloop.plant.effects.actuator_lag import ActuatorLag
from jitterloop.plant.effects.backlash import Backlash
from jitterloop.plant.effects.base import Effect, EffectError
from jitterloop.plant.effects.coulomb_friction import CoulombFriction
from jitterloop.plant.effects.dead_time import DeadTime
from jitterloop.plant.effects.dead_zone import DeadZone
from jitterloop.plant.effects.gain_mismatch import GainMismatch
from jitterloop.plant.effects.input_offset import InputOffset
from jitterloop.plant.effects.asymmetric_friction import AsymmetricFriction
from jitterloop.plant.effects.state_nonlinearity import StateNonlinearity
from jitterloop.plant.effects.output_nonlinearity import StaticOutputNonlinearity
from jitterloop.plant.effects.output_saturation import OutputSaturation
from jitterloop.plant.effects.packet_loss import PacketLoss
from jitterloop.plant.effects.quantization import Quantization
from jitterloop.plant.effects.saturation import Saturation
from jitterloop.plant.effects.sensor_offset import SensorOffset
from jitterloop.plant.effects.variable_delay import VariableDelay

__all__ = ["EFFECTS", "VOCABULARY", "make_effect", "effect_class"]

#: Every effect class by its vocabulary name, in the issue's order, then the
#: output-side additions for real data, then the physics of real rigs (issue 11).
EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (
        VariableDelay,
        DeadTime,
        Saturation,
        DeadZone,
        Backlash,
        CoulombFriction,
        Quantization,
        ActuatorLag,
        GainMismatch,
        SensorOffset,
        PacketLoss,
        OutputSaturation,
        StaticOutputNonlinearity,
        InputOffset,
        AsymmetricFriction,
        StateNonlinearity,
        AbsoluteOutput,
    )
}

#: The words a diagnosis may answer with: ``none`` and every effect.
VOCABULARY: tuple[str, ...] = ("none",) + tuple(EFFECTS)


def effect_class(name: str) -> type[Effect]:
    """The class of effect ``name``; an unknown name lists the valid ones."""
    try:
        return EFFECTS[name]
    except KeyError:
        raise EffectError(f"unknown effect {name!r}; valid effects: {', '.join(EFFECTS)}") from None


def make_effect(name: str, **params) -> Effect:
    """Build an effect by name.

    Examples
    --------
    >>> make_effect("dead_zone", width=0.2)
    DeadZone(width=0.2)
    """
    cls = effect_class(name)
    valid = cls.field_names()
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise EffectError(f"{name}: unknown parameter(s) {', '.join(unknown)}; valid parameters: {', '.join(valid)}")
    try:
        return cls(**params)
    except TypeError as exc:
        raise EffectError(f"{name}: {exc}; parameters: {', '.join(cls.param_names)}") from None
