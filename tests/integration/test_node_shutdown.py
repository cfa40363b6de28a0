"""heli-fcs stops on SIGTERM wherever in its loop the signal lands."""

from __future__ import annotations

from fcs.tick import Shutdown


def test_the_shutdown_request_is_not_caught_by_the_loops_except_exception_guards() -> None:
    # The plant and GCS parsers and the message handlers guard with `except Exception`; a SIGTERM
    # raised inside one of them must still reach NodeHost.run (seen in the compose netns test:
    # a swallowed request kept a controller running until SIGKILL).
    caught = None
    try:
        try:
            raise Shutdown()
        except Exception:  # what the guards do
            caught = "swallowed"
    except Shutdown:
        caught = "reached run()"
    assert caught == "reached run()"
