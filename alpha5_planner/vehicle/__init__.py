"""The vehicle under the arm: the tank's frame, where to park, a base that moves.

- :mod:`.tank`: a scene in the tank's frame with the vehicle's mount and body; the scene seen from
  the arm's base at any vehicle pose; the vehicle's own box against the tank.
- :mod:`.park`: vehicle poses from which a whole pick is feasible and stays clear when the base
  drifts (``alpha5 park``), and the order to visit several fish.
- :mod:`.mavlink`: the vehicle's pose from a MAVLink stream, and a simulated vehicle speaking it.
- :mod:`.monitor`: the base's drift against a plan's robustness: hold the arm when it is exceeded
  or when the pose is too old; the reactive mode's obstacle source at the vehicle's pose.
- :mod:`.replay`: a timed trajectory streamed to the arm with the monitor consulted every tick.
"""

from .tank import Drift, Tank, VehiclePose

__all__ = ["Drift", "Tank", "VehiclePose"]
