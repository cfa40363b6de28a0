"""Ground tools: everything that runs off the vehicles.

============  ===============================================================================
subpackage    what it owns
============  ===============================================================================
``sim``       the in-process runner, metrics, reports, plots, telemetry logs read back
``station``   the ground-station client and the fleet-wide commands (``heli-gcs``)
``web``       the live view and replay in the browser (``heli-gcs web``)
``fleet``     launching, watching and recording a fleet of processes; router, hub, compose, security
``missions``  mission scripts and mission runs (``heli-fleet up --mission``, ``heli-fleet demo``)
``cli``       the ``heli-gcs`` and ``heli-fleet`` command lines
============  ===============================================================================

Imports go down that table (``sim`` at the bottom), never up; the layer contracts in
``pyproject.toml`` check it. The vehicles are reached only over MAVLink.
"""
