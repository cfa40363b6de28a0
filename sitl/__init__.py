"""heli-sitl: the software-in-the-loop 6-DOF plant of a helicopter fleet.

Pure physics (``model``, ``actuators``, ``disturbances``, ``trim``, ``fleet``) with no sockets
or clocks. ``sitl`` never imports ``fcs``: the two meet in a runner or over a MAVLink link.
"""
