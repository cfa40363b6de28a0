"""Fleet infrastructure: the processes of a SITL fleet and their lifecycle (:mod:`.launcher`,
:mod:`.up`), the run record written around them (:mod:`.run_record`), the embedded Zenoh router
(:mod:`.router`), the ground-station hub and telemetry recorder (:mod:`.hub`), health checks
(:mod:`.health`), docker compose files (:mod:`.compose`) and Zenoh credentials (:mod:`.secure`)."""
