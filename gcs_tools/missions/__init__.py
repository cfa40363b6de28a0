"""Mission scripts: the TOML format and the runner that flies its steps through a ground station
(:mod:`.script`), and a whole mission run on a launched fleet, ``heli-fleet up --mission`` and
``heli-fleet demo`` (:mod:`.flight`)."""
