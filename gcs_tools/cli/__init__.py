"""The command lines: ``heli-gcs`` (:mod:`.gcs`) and ``heli-fleet`` (:mod:`.fleet`). They parse
arguments and wire the other subpackages together; the work happens there."""
