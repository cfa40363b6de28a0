"""``heli-gcs web``: the fleet in a browser. The HTTP server and its event stream (:mod:`.server`),
the frames it shows built from ground-station state (:mod:`.fleet_view`), the replay of a recorded
run (:mod:`.replay`) and the page itself (``static/``)."""
