"""Ground-station tools (``heli-gcs``) and the fleet launcher (``heli-fleet``)."""
