"""Simulation and analysis: the in-process fleet runner (:mod:`.inprocess`), the metrics of a run
(:mod:`.metrics`, :mod:`.mission_metrics`), what a run writes (:mod:`.report`, :mod:`.plots`,
:mod:`.html_report`), reading telemetry logs and the world's record back (:mod:`.tlog`,
:mod:`.world_record`), scaled scenarios (:mod:`.scale_scenario`) and the progress line.
Nothing here opens a socket or starts a process."""
