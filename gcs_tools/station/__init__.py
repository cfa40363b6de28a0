"""The ground station as a client library: one MAVLink socket to a fleet (:mod:`.ground_station`),
the fleet-wide commands built on it (:mod:`.fleet_commands`) and the formation shapes and graphs
they send (:mod:`.formation_shapes`). ``heli-gcs``, the web view and the mission runner use it;
it knows the vehicles only through what they say over MAVLink."""
