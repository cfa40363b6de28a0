"""The ground station as a client library: :class:`.ground_station.GroundStation`, a facade over its
link (:mod:`.link`: one MAVLink socket to a fleet, the receive loop and the table of the nodes heard,
:mod:`.vehicle_state`) and its parts (:mod:`.action`, :mod:`.params`, :mod:`.formation_protocol`,
:mod:`.leader_path`); the fleet-wide operations built on it (:mod:`.fleet_commands`) and the
formation shapes and graphs they send (:mod:`.formation_shapes`). ``heli-gcs``, the web view and
the mission runner use it; it knows the vehicles only through what they say over MAVLink."""
