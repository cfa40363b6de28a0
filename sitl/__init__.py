"""heli-sitl: the software-in-the-loop 6-DOF plant of a helicopter fleet.

Pure physics with no sockets or clocks: ``model``, ``actuators``, ``disturbances``, ``ground``,
``trim`` and ``fleet``. The world process (``world``, ``hil_link``, ``heli-sitl serve``) serves
that plant to the flight controllers over MAVLink HIL links on one fleet clock. ``sitl`` never
imports ``fcs``: the two meet in a runner or over a link.
"""
