"""quadlink: the companion-computer side.

Sliding mode control (SMC), adaptive SMC (ASMC) and neural-network modulation gains
(ABPSMC, ALMSMC, ARBFSMC) for a quadrotor, after the thesis in ``shared/seeds`` (chapters 4-5),
flying a MAVLink vehicle.  The flight path needs numpy and pymavlink only.
"""

__version__ = "0.2.0"
