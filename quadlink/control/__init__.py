"""Chapter 4's sliding-mode cascade (pure control laws, no I/O) and its pluggable modulation gains."""

from quadlink.control.api import AttitudeCommand, ChannelLaw, ChannelOutput, Controller, ControlOutput
from quadlink.control.cascade import CascadeController, input_limits
from quadlink.control.factory import (
    build_controller,
    controller_names,
    controller_registry,
    make_controller,
)
from quadlink.control.modulation_gain import (
    FixedGain,
    ModulationGain,
    ThesisAdaptiveGain,
    TrackingAdaptiveGain,
)
from quadlink.control.params import CHANNELS, PRESET_NAMES, get_preset
from quadlink.reference import RefSample

__all__ = [
    "CHANNELS",
    "AttitudeCommand",
    "ChannelLaw",
    "ChannelOutput",
    "PRESET_NAMES",
    "CascadeController",
    "ControlOutput",
    "Controller",
    "FixedGain",
    "ModulationGain",
    "RefSample",
    "ThesisAdaptiveGain",
    "TrackingAdaptiveGain",
    "build_controller",
    "controller_names",
    "controller_registry",
    "get_preset",
    "input_limits",
    "make_controller",
]
