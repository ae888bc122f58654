"""sim_vehicle: a SITL-style simulated quadrotor that speaks MAVLink 2 over UDP.

Physics after the thesis in ``shared/seeds`` (chapter 3, Eq. 3.39, Table 4.1).  Imports nothing
from ``quadlink``: the two share only MAVLink.
"""

__version__ = "0.2.0"
