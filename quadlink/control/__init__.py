"""Controllers (pure laws, no I/O): chapter 4's sliding-mode cascade with its pluggable modulation
gains, two baselines that are not the thesis's (super-twisting SMC, SE(3) geometric), the controller
API they share, their parameter files and the registry that builds them by name.

``make_controller(name, model=None, params=None)`` builds one; ``controller_names()`` lists the
built-ins and the installed plug-ins (entry-point group ``quadlink.controllers``, docs/extending.md).
"""

from quadlink.control.api import AttitudeCommand, ChannelLaw, ChannelOutput, Controller, ControlOutput
from quadlink.control.cascade import CascadeController, input_limits
from quadlink.control.factory import (
    BUILTIN,
    ENTRY_POINT_GROUP,
    ControllerError,
    build_controller,
    controller_factory,
    controller_names,
    make_controller,
)
from quadlink.control.modulation_gain import (
    FixedGain,
    ModulationGain,
    ThesisAdaptiveGain,
    TrackingAdaptiveGain,
)
from quadlink.control.params import (
    CHANNELS,
    PRESET_NAMES,
    ControllerParams,
    ParamsError,
    ParamsFileError,
    get_preset,
    load_params,
    resolve_params,
)
from quadlink.reference import RefSample

__all__ = [
    "BUILTIN",
    "CHANNELS",
    "ENTRY_POINT_GROUP",
    "PRESET_NAMES",
    "AttitudeCommand",
    "CascadeController",
    "ChannelLaw",
    "ChannelOutput",
    "ControlOutput",
    "Controller",
    "ControllerError",
    "ControllerParams",
    "FixedGain",
    "ModulationGain",
    "ParamsError",
    "ParamsFileError",
    "RefSample",
    "ThesisAdaptiveGain",
    "TrackingAdaptiveGain",
    "build_controller",
    "controller_factory",
    "controller_names",
    "get_preset",
    "input_limits",
    "load_params",
    "make_controller",
    "resolve_params",
]
